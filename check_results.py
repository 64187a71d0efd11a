"""Check your runs against what correct solutions reach: are your curves those of a correct one?

    python check_results.py                      # every run under logs/
    python check_results.py logs/experiments     # only the runs of experiments.py
    python experiments.py all --check            # run what is missing or stale, then check

For each handout run it finds (the newest run of each configuration and seed that completed with
your current ``trainer.py`` and ``run_episode.py``, as ``plot_results.py`` chooses them), it
compares three numbers (``run_metrics.RunMetrics``, the numbers ``experiments.py`` prints too)
with the band that runs of correct solutions fall in, over several seeds
(``expected_results.json``):

- the success rate averaged over the last 50 epochs;
- the first epoch at which the success rate averaged over 50 epochs (that one and the 49
  before it) reaches 0.9, or "never";
- the total reward averaged over the last 50 epochs.

For 15 bits it also checks the order of the four runs of one seed: no HER below final, random
and future, and the three HER runs close to each other. A run outside its band is reported with
how far outside it is and which part of the code to look at first. It prints a table, and exits
with 0 only when every handout run found is within its band (1 if not, 2 for bad input).
A run with other flags than the handout's has no band and is not checked. Nor is a handout run
whose band cannot tell a correct solution from a wrong one: the report shows its numbers and
says why (the reason is in ``expected_results.json``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from command_line import OneLineErrorParser, fail, integer_at_least
from experiments import DEFAULT_LOG_ROOT, no_such_folder, select_runs
from run_metrics import (
    HEADINGS,
    RunFolder,
    choose_runs,
    find_run_folders,
    metrics_of_folder,
    other_flags,
)
from run_records import package_versions

REPO = Path(__file__).resolve().parent
BANDS_FILE = REPO / "expected_results.json"
MIN_SEEDS = 5  # a run's band is checked only if it was measured over this many seeds
METRICS = ("success", "first_090", "reward")  # the fields of run_metrics.RunMetrics, in order


class CheckError(Exception):
    """Bad input (a missing folder, no handout run, an unreadable bands file): one line."""


# ---------------------------------------------------------------------------------------------
# Bands: which handout run a folder is, and whether a number is inside.

def load_bands(path: Path = BANDS_FILE) -> dict[str, Any]:
    try:
        bands = json.loads(path.read_text())
        bands["runs"]  # noqa: B018 (checks the key is there)
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise CheckError(f"cannot read the bands file {path} ({error})") from None
    return bands


def handout_run(config: dict[str, Any], bands: dict[str, Any]) -> dict[str, Any] | None:
    """The bands entry of the handout run this config is, or None (another run, or other
    flags than the handout's)."""
    if other_flags(config):
        return None
    for entry in [*bands["runs"], *unmeasured_entries(bands)]:
        same = all(config.get(key) == entry[key] for key in ("env", "num_epochs", "her_type"))
        if same and (entry["env"] != "bit_flip" or config.get("num_bits") == entry["num_bits"]):
            return entry
    return None


def checked_entry(config: dict[str, Any], bands: dict[str, Any]) -> bool:
    """Whether this config is a handout run that the bands check (not one marked not checked)."""
    entry = handout_run(config, bands)
    return entry is not None and not entry.get("not_checked")


def unmeasured_entries(bands: dict[str, Any]) -> list[dict[str, Any]]:
    """An entry without seeds for each handout run the bands file has no band for yet, so that
    such a run is reported as "no band yet", not as a run with other flags."""
    known = {(e["env"], e["num_bits"], e["num_epochs"], e["her_type"]) for e in bands["runs"]}
    return [{"name": spec.name.rsplit("_seed", 1)[0], "env": spec.env, "num_bits": spec.num_bits,
             "num_epochs": spec.num_epochs, "her_type": spec.her_type, "seeds": []}
            for spec in select_runs(["all"])
            if (spec.env, spec.num_bits, spec.num_epochs, spec.her_type) not in known]


def outside(metric: str, value: Any, band: dict[str, Any]) -> str | None:
    """None if ``value`` is inside ``band``, else how far outside, in words."""
    if metric == "first_090":
        if value is None:
            return None if band["never"] else (f"never reaches 0.9; correct solutions do by "
                                               f"epoch {band['high']}")
        if band["low"] is None:
            return f"reaches 0.9 at epoch {value}; correct solutions never do"
        if value > band["high"]:
            return f"epoch {value} is {value - band['high']} epochs later than the band"
        if value < band["low"]:
            return f"epoch {value} is {band['low'] - value} epochs earlier than the band"
        return None
    low, high = band["low"], band["high"]
    digits = 3 if metric == "success" else 1
    if value < low:
        return f"{value:.{digits}f} is {low - value:.{digits}f} below the band"
    if value > high:
        return f"{value:.{digits}f} is {value - high:.{digits}f} above the band"
    return None


def band_text(metric: str, band: dict[str, Any]) -> str:
    if metric == "first_090":
        if band["low"] is None:
            return "never"
        return f"{band['low']}–{band['high']}" + (" or never" if band["never"] else "")
    digits = 3 if metric == "success" else 1
    return f"{band['low']:.{digits}f} to {band['high']:.{digits}f}"


def value_text(metric: str, value: Any) -> str:
    if metric == "first_090":
        return "never" if value is None else str(value)
    return f"{value:.3f}" if metric == "success" else f"{value:.1f}"


# ---------------------------------------------------------------------------------------------
# Hints: where to look first. They name code, not reasons.

SUCCEEDED = ("look first at run_episode.py: how `succeeded` is set (a success at any step of "
             "the episode counts)")
RETURN = ("look first at run_episode.py: the reward added to episodic_return at each step, and "
          "that the loop continues from next_state")
EPISODE = ("look first at run_episode.py: which action is taken at each step, what each "
           "transition holds, where the next step starts from and when the episode ends")


def relabel_hint(her_type: str) -> str:
    return (f"look first at trainer.py, update_replay_buffer's '{her_type}' branch: whether its "
            "relabeled copies are added, which goal each copy's two observations carry, and "
            "which reward is stored for that goal")


def draw_hint(her_type: str) -> str:
    return (f"look first at trainer.py, update_replay_buffer's '{her_type}' branch: which "
            "transitions its new goals are drawn from, and how many copies it adds")


def hint(her_type: str, problems: dict[str, str | None], values: dict[str, Any],
         bands: dict[str, Any]) -> str:
    """Where to look first for a run with the out-of-band ``problems`` ``{metric: words}``."""
    low_success = problems["success"] is not None and values["success"] < bands["success"]["low"]
    if low_success and problems["reward"] is None:
        return SUCCEEDED  # the episodes go as well as a correct solution's: the count is off
    if problems["reward"] is not None and problems["success"] is None:
        if values["reward"] > bands["reward"]["high"]:
            return RETURN
        return (RETURN if her_type == "no_hindsight" else
                relabel_hint(her_type) + "; then " + RETURN.removeprefix("look first at "))
    high = [m for m in ("success", "reward") if problems[m] is not None
            and values[m] > bands[m]["high"]]
    if high:
        return SUCCEEDED + "; and " + RETURN.removeprefix("look first at ")
    if her_type == "no_hindsight":
        return EPISODE
    if problems["success"] is None and problems["first_090"] is not None:
        return draw_hint(her_type)
    return relabel_hint(her_type)


# ---------------------------------------------------------------------------------------------
# Checking the runs.

@dataclass
class Checked:
    """One handout run found, with its numbers and what is outside its band."""

    run: RunFolder
    entry: dict[str, Any]
    values: dict[str, Any]
    problems: dict[str, str | None] = field(default_factory=dict)
    hint: str = ""

    @property
    def ok(self) -> bool:
        return all(problem is None for problem in self.problems.values())


def check_run(run: RunFolder, entry: dict[str, Any], values: dict[str, Any]) -> Checked:
    checked = Checked(run, entry, values)
    checked.problems = {m: outside(m, values[m], entry["bands"][m]) for m in METRICS}
    if not checked.ok:
        checked.hint = hint(entry["her_type"], checked.problems, values, entry["bands"])
    return checked


def check_order(checked: Sequence[Checked], order: dict[str, Any]) -> tuple[list[str], int]:
    """For each seed with all four 15-bit runs: no HER < final, random, future, and the three
    close to each other. One line per failure, and the number of seeds checked."""
    by_seed: dict[Any, dict[str, Checked]] = {}
    for item in checked:
        if item.entry["env"] == "bit_flip" and item.entry["num_bits"] == 15:
            by_seed.setdefault(item.run.seed, {})[item.entry["her_type"]] = item
    failures = []
    her_types = ("final", "random", "future")
    seeds = 0
    for seed, runs in sorted(by_seed.items(), key=lambda pair: str(pair[0])):
        if set(runs) != {"no_hindsight", *her_types}:
            continue
        seeds += 1
        no_her = runs["no_hindsight"].values["success"]
        for her_type in her_types:
            gap = runs[her_type].values["success"] - no_her
            if gap < order["min_success_gap"]:
                failures.append(
                    f"15 bits, seed {seed}: {her_type} is no better than no HER (success "
                    f"{runs[her_type].values['success']:.3f} against {no_her:.3f}; correct "
                    f"solutions: at least {order['min_success_gap']:.2f} above): "
                    + relabel_hint(her_type))
        firsts = {h: runs[h].values["first_090"] for h in her_types}
        if any(value is None for value in firsts.values()):
            continue  # a HER run that never reaches 0.9 is already out of its band
        slow = max(firsts, key=firsts.get)
        fast = min(firsts, key=firsts.get)
        spread = firsts[slow] - firsts[fast]
        if spread > order["max_first_epoch_spread"]:
            failures.append(
                f"15 bits, seed {seed}: {slow} reaches 0.9 {spread} epochs after {fast} "
                f"(correct solutions: at most {order['max_first_epoch_spread']}): "
                + draw_hint(slow))
    return failures, seeds


def describe(entry: dict[str, Any]) -> str:
    size = f"{entry['num_bits']} bits" if entry["env"] == "bit_flip" else "Sawyer reach"
    her = "no HER" if entry["her_type"] == "no_hindsight" else entry["her_type"]
    return f"{size}, {her}"


def table(checked: Sequence[Checked], not_checked: Sequence[tuple[Checked, str]] = ()) -> str:
    """One row per run: its numbers with their bands (or "not checked") and the verdict."""
    rows = ["| run | seed | " + " | ".join(HEADINGS[m] for m in METRICS) + " | verdict |",
            "|---|---|" + "---|" * len(METRICS) + "---|"]
    for item in checked:
        cells = []
        for metric in METRICS:
            mark = "" if item.problems[metric] is None else " ✗"
            cells.append(f"{value_text(metric, item.values[metric])}{mark} "
                         f"({band_text(metric, item.entry['bands'][metric])})")
        rows.append(f"| {describe(item.entry)} | {item.run.seed} | {' | '.join(cells)} | "
                    f"{'in band' if item.ok else 'OUT OF BAND'} |")
    for item, _ in not_checked:
        cells = [value_text(metric, item.values[metric]) for metric in METRICS]
        rows.append(f"| {describe(item.entry)} | {item.run.seed} | {' | '.join(cells)} | "
                    "not checked |")
    return "\n".join(rows)


def handout_order(bands: dict[str, Any]) -> list[str]:
    return [entry["name"] for entry in bands["runs"]]


def package_note(entries: Sequence[dict[str, Any]], bands: dict[str, Any]) -> str | None:
    """A note naming the packages whose versions differ from those the ``entries``' bands were
    measured with, or None."""
    ours = package_versions()
    measurements = {str(m.get("id")): m for m in bands.get("measurements", [])}
    differ: list[str] = []
    for entry in entries:
        theirs = measurements.get(str(entry.get("measurement")), {}).get("packages", {})
        differ += [f"{name} {ours.get(name)} (bands: {version})"
                   for name, version in theirs.items()
                   if name != "python" and ours.get(name) != version
                   and f"{name} {ours.get(name)} (bands: {version})" not in differ]
    if not differ:
        return None
    return "note: the bands were measured with other package versions: " + ", ".join(differ)


def check(folders: Sequence[str], bands: dict[str, Any], min_seeds: int = MIN_SEEDS
          ) -> tuple[str, bool]:
    """The report of the runs in ``folders`` and whether all of them are in band.

    A band measured over fewer than ``min_seeds`` seeds is shown as not measured yet; an entry
    with a ``not_checked`` reason is shown with its numbers and that reason.
    """
    paths: list[Path] = []
    for name in folders:
        folder = Path(name)
        if not folder.is_dir():
            raise CheckError(no_such_folder(folder))
        paths += [path for path in find_run_folders(folder) if path not in paths]
    chosen, left_out = choose_runs(paths)
    lines: list[str] = []
    checked: list[Checked] = []
    not_checked: list[tuple[Checked, str]] = []
    unmeasured: list[str] = []
    not_handout = 0
    for run in chosen:
        entry = handout_run(run.config, bands)
        if entry is None:
            not_handout += 1
            continue
        if len(entry.get("seeds", bands["seeds"])) < min_seeds:
            unmeasured.append(f"\nno band yet for {run.path}: measured over "
                              f"{len(entry['seeds'])} seeds only, not checked")
            continue
        try:
            values = metrics_of_folder(run.path).to_dict()
        except ValueError as error:
            lines.append(f"not checked {run.path}: {error}")
            continue
        if entry.get("not_checked"):
            not_checked.append((Checked(run, entry, values), entry["not_checked"]))
        else:
            checked.append(check_run(run, entry, values))
    # A handout run left out (stale, crashed, unfinished) with no newer run of its seed has not
    # been checked: the check does not pass until it is rerun.
    covered = {(run.configuration, json.dumps(run.seed)) for run in chosen}
    unchecked = [run for run in left_out if run.config and checked_entry(run.config, bands)
                 and (run.configuration, json.dumps(run.seed)) not in covered
                 and not run.reason.startswith("an older run")]
    if not checked and not unchecked and not unmeasured and not not_checked:
        raise CheckError(f"no handout run found in {', '.join(folders)}"
                         + (f" ({not_handout} runs with other flags)" if not_handout else "")
                         + f"; run them with python experiments.py all, which writes them into "
                           f"{DEFAULT_LOG_ROOT}/")
    names = handout_order(bands)
    order = sorted(checked, key=lambda c: (names.index(c.entry["name"]), str(c.run.seed)))
    not_checked.sort(key=lambda pair: (names.index(pair[0].entry["name"]), str(pair[0].run.seed)))
    lines.insert(0, table(order, not_checked))
    for item in order:
        if not item.ok:
            where = "; ".join(p for p in item.problems.values() if p is not None)
            lines.append(f"\nOUT OF BAND {describe(item.entry)}, seed {item.run.seed} "
                         f"({item.run.path}): {where}.\n  {item.hint}")
    order_failures, order_seeds = check_order(order, bands["order_15bits"])
    lines += [f"\nORDER {failure}" for failure in order_failures]
    for run in unchecked:
        lines.append(f"\nNOT CHECKED {run.path}: {run.reason}; run it again")
    for reason in dict.fromkeys(f"{describe(item.entry)}: {why}" for item, why in not_checked):
        lines.append(f"\nnot checked, {reason}")
    lines += unmeasured
    if not_handout:
        lines.append(f"\n{not_handout} runs with other flags than the handout's have no band "
                     "and were not checked")
    note = package_note([item.entry for item in order], bands)
    if note:
        lines.append(f"\n{note}")
    passed = all(item.ok for item in order) and not order_failures and not unchecked
    found = len(order)
    summary = f"{sum(item.ok for item in order)} of {found} handout runs within their bands"
    if order_seeds:
        summary += (f"; 15-bit order {'as expected' if not order_failures else 'NOT as expected'}"
                    f" for {order_seeds} seed{'s' if order_seeds > 1 else ''}")
    if unchecked:
        summary += f"; {len(unchecked)} run{'s' if len(unchecked) > 1 else ''} not checked"
    if not order and not unchecked:
        # Only runs without a band to check: nothing was checked, so nothing passed.
        lines.append("\nno handout run had a band to check it against: NOT CHECKED")
        return "\n".join(lines), False
    lines.append(f"\n{summary}: {'PASS' if passed else 'FAIL'}")
    return "\n".join(lines), passed


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(
        prog="check_results.py",
        description="Check your runs against the bands that runs of correct solutions fall in.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("log_root", nargs="*", default=["logs"], metavar="LOG_ROOT",
                        help="folders to search for run folders, at every depth")
    parser.add_argument("--bands", default=str(BANDS_FILE),
                        help="the bands file (made by the course staff from their runs)")
    parser.add_argument("--min_seeds", type=integer_at_least(1), default=MIN_SEEDS,
                        help="check only bands measured over at least this many seeds")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        report, passed = check(args.log_root, load_bands(Path(args.bands)), args.min_seeds)
    except CheckError as error:
        fail("check_results.py", str(error))
    print(report)
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())

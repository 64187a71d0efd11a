"""Make ``expected_results.json``, the bands of the self-check, from runs of the reference solution.

    python -m research.make_bands                 # run the 10 handout runs x seeds 42-46, write
    python -m research.make_bands --only 3c       # rerun only problem 3c's runs, merge them in
    python -m research.make_bands --only bit_flip_25bits_final   # or only the runs named
    python -m research.make_bands --no_run        # write from the runs already in --log_root
    python -m research.make_bands --from_file     # no run read: redo the notes and the docs
    python -m research.make_bands --write_docs    # only regenerate the Markdown from the file

Runs every handout run (``experiments.py all``) for each seed into ``--log_root``, skipping those
done already with the current code, then reads each run's TensorBoard events with the same code
as ``check_results.py`` (``run_metrics``) and writes, per run: the three numbers of every seed
and the band a correct solution is expected to fall in. Then it regenerates the tables between
the ``<!-- BEGIN GENERATED expected_results -->`` and ``<!-- END GENERATED expected_results -->``
lines of README.md and HOMEWORK.md from the file. Run it with the reference solution in
trainer.py and run_episode.py; never type numbers into the file.

``--only NAME ...`` (a problem such as ``3c``, or a run such as ``bit_flip_25bits_final``) makes
the entries of just those runs, after a term changes their flags, and merges them into the
file; the other entries are kept as they are. Each writing is one entry of ``measurements``
(when the runs ran, with which code and packages, on what machine, how long they took, which
runs it made), and each run's entry names the measurement it came from, so the file stays true
of every entry after a partial rerun. With ``--no_run`` a handout run with fewer than 5 seeds
done gets an entry from the seeds it has, which ``check_results.py`` shows but does not check
(``check_results.MIN_SEEDS``).

A run in ``NOT_CHECKED`` gets a ``not_checked`` reason, made from its seeds' numbers:
``check_results.py`` shows its numbers and that reason, and does not check it. Sawyer reach
without HER is one: over seeds 42-46 the reference's success rate ranged from about 0.5 to 1.0,
so its band (widened by the margin) held nearly every success rate and told nothing.

The margin (see ``band``): each band is the seeds' range [lo, hi] widened on both sides by
m = max(hi - lo, floor). With 5 seeds a sixth correct seed falls outside [lo, hi] with
probability 2/6, which would fail too many correct solutions; the expected range of 5 normal
samples is about 2.3 standard deviations, so [lo - m, hi + m] spans about +-3.5 standard
deviations around the middle. The floors stand in for a spread that 5 seeds did not show:
success 0.02 (16 of the 800 episodes averaged, one epoch's worth), total reward three standard
errors of the run's own 50-epoch mean (the largest over the seeds; at least 1% of the mean, for
runs whose every episode fails and whose reward therefore never varies), first epoch 10% of the
seeds' mean epoch (at least 5 epochs).
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import statistics
import sys
import textwrap
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import check_results
import experiments
from command_line import OneLineErrorParser, fail, integer_at_least
from config import DEFAULTS, TrainConfig
from course.docs import generated_docs
from run_metrics import (
    HEADINGS,
    LAST_EPOCHS,
    LEVEL,
    REWARD_TAG,
    WINDOW,
    load_scalars,
    metrics_of_folder,
    values_in_epoch_order,
)
from run_records import package_versions, read_config, student_code_hashes

PROG = "python -m research.make_bands"
REPO = Path(__file__).resolve().parent.parent
SEEDS = tuple(range(42, 47))
DOCS = (REPO / "README.md", REPO / "HOMEWORK.md")
BLOCK = "expected_results"  # the generated block of README.md and HOMEWORK.md
SUCCESS_FLOOR = 0.02
REWARD_STANDARD_ERRORS = 3.0
REWARD_MIN_FRACTION = 0.01
FIRST_EPOCH_FRACTION, FIRST_EPOCH_MIN = 0.10, 5
ABOUT = ("Bands of the handout runs for check_results.py, made by python -m research.make_bands "
         "from runs of the reference solution; never edit by hand.")
# Handout runs whose band cannot tell a correct solution from a wrong one, and why; the
# not_checked reason adds the seeds' numbers (``not_checked_reason``).
NOT_CHECKED = {
    "sawyer_reach_no_hindsight": "correct solutions without HER differ too much from seed to "
                                 "seed",
}


# ---------------------------------------------------------------------------------------------
# Bands from the seeds' numbers.

def band(values: Sequence[float], floor: float, low_limit: float | None = None,
         high_limit: float | None = None) -> dict[str, float]:
    """[lo - m, hi + m] with m = max(hi - lo, floor), clipped to the limits given."""
    low, high = min(values), max(values)
    margin = max(high - low, floor)
    low, high = low - margin, high + margin
    if low_limit is not None:
        low = max(low, low_limit)
    if high_limit is not None:
        high = min(high, high_limit)
    return {"low": round(low, 4), "high": round(high, 4)}


def first_epoch_band(values: Sequence[int | None], num_epochs: int) -> dict[str, Any]:
    """The band of the first epoch whose 50-epoch mean reaches 0.9, within the run's epochs
    (counted from 0); ``never`` if a seed never reached it (then "never" is also accepted)."""
    reached = [v for v in values if v is not None]
    never = len(reached) < len(values)
    if not reached:
        return {"low": None, "high": None, "never": True}
    floor = max(FIRST_EPOCH_FRACTION * statistics.mean(reached), FIRST_EPOCH_MIN)
    limits = band(reached, floor, low_limit=WINDOW - 1, high_limit=num_epochs - 1)
    return {"low": int(limits["low"] // 1), "high": int(-(-limits["high"] // 1)), "never": never}


def reward_floor(run_dirs: Sequence[Path]) -> float:
    """Three standard errors of a run's 50-epoch mean total reward, the largest over the seeds:
    how much the mean moves with the episodes' random starts and goals alone; at least 1% of
    the mean."""
    errors, means = [], []
    for run_dir in run_dirs:
        last = values_in_epoch_order(load_scalars(run_dir), REWARD_TAG)[-LAST_EPOCHS:]
        errors.append(statistics.pstdev(last) / len(last) ** 0.5)
        means.append(statistics.mean(last))
    return max(REWARD_STANDARD_ERRORS * max(errors),
               REWARD_MIN_FRACTION * abs(statistics.mean(means)))


def entry_name(spec: experiments.RunSpec) -> str:
    """The bands file's name of a handout run: its run folder's name without the seed."""
    return spec.name.rsplit("_seed", 1)[0]


def run_entry(spec: experiments.RunSpec, run_dirs: dict[int, Path],
              measurement: int) -> dict[str, Any]:
    """The bands file's entry of one handout run, from the folders of its seeds (at least one),
    made in the writing ``measurement``."""
    measured = {seed: metrics_of_folder(path).to_dict() for seed, path in run_dirs.items()}
    steps = TrainConfig(env=spec.env, num_bits=spec.num_bits).steps_per_episode()
    worst = -float(DEFAULTS.num_episodes * steps)  # every episode fails: -1 at every step
    bands = {
        "success": band([m["success"] for m in measured.values()], SUCCESS_FLOOR, 0.0, 1.0),
        "reward": band([m["reward"] for m in measured.values()],
                       reward_floor(list(run_dirs.values())), worst, 0.0),
        "first_090": first_epoch_band([m["first_090"] for m in measured.values()],
                                      spec.num_epochs),
    }
    return {
        "name": entry_name(spec), "env": spec.env, "num_bits": spec.num_bits,
        "num_epochs": spec.num_epochs, "her_type": spec.her_type,
        "problems": experiments.problems_of(spec), "seeds": sorted(run_dirs),
        "measured": {str(seed): {k: (round(v, 4) if isinstance(v, float) else v)
                                 for k, v in m.items()} for seed, m in measured.items()},
        "bands": bands, "measurement": measurement,
    }


def not_checked_reason(entry: dict[str, Any]) -> str | None:
    """Why ``check_results.py`` does not check this run (``NOT_CHECKED``, with its seeds'
    numbers), or None for a run it checks."""
    why = NOT_CHECKED.get(entry["name"])
    if why is None:
        return None
    values = list(entry["measured"].values())
    success = [v["success"] for v in values]
    never = sum(v["first_090"] is None for v in values)
    seeds = f"{len(values)} seeds of correct solutions"
    spread = f"their success rates ranged from {min(success):.3f} to {max(success):.3f}"
    if never:
        spread += f" and {never} never reached a {WINDOW}-epoch mean of {LEVEL}"
    return (f"{why}: over {seeds}, {spread}, so no band tells a correct solution from a wrong "
            "one; the code this run uses is checked by the other runs")


def order_entry(entries: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The 15-bit order: no HER below every HER type by at least half the smallest gap the seeds
    showed; the spread of the three HER types' first epochs at most twice the largest the seeds
    showed (at least 10 epochs)."""
    runs = {e["her_type"]: e["measured"] for e in entries
            if e["env"] == "bit_flip" and e["num_bits"] == 15}
    seeds = [s for s in runs["no_hindsight"] if all(s in runs[h] for h in runs)]
    her_types = ("final", "random", "future")
    gaps = [runs[h][s]["success"] - runs["no_hindsight"][s]["success"]
            for h in her_types for s in seeds]
    spreads = [max(runs[h][s]["first_090"] for h in her_types)
               - min(runs[h][s]["first_090"] for h in her_types) for s in seeds]
    return {"min_success_gap": round(min(gaps) / 2, 4),
            "smallest_gap_measured": round(min(gaps), 4),
            "max_first_epoch_spread": max(2 * max(spreads), 10),
            "largest_spread_measured": max(spreads)}


# ---------------------------------------------------------------------------------------------
# The file: one writing's measurement, merging entries, and what follows from the numbers.

def measurement_record(number: int, runs: Sequence[experiments.RunSpec], log_root: Path,
                       workers: int, command: str) -> dict[str, Any]:
    """What one writing measured: which runs, with which code, where, when and how long."""
    times = [run_seconds(log_root / run.name) for run in runs]
    starts = [t[1] for t in times if t[1]]
    ends = [t[2] for t in times if t[2]]
    return {
        "id": number, "command": command,
        "runs": list(dict.fromkeys(entry_name(run) for run in runs)),
        "run_count": len(runs),
        "packages": package_versions(),
        "platform": f"{platform.system()} {platform.machine()}, {os.cpu_count()} CPUs",
        "student_code": student_code_hashes(),
        "workers": workers,
        "runs_started": min(starts), "runs_ended": max(ends),
        "runs_elapsed_seconds": round((datetime.fromisoformat(max(ends))
                                       - datetime.fromisoformat(min(starts))).total_seconds()),
        "run_seconds_total": round(sum(t[0] for t in times if t[0] is not None)),
        "this_command_seconds": None,
    }


def upgraded(bands: dict[str, Any]) -> dict[str, Any]:
    """A bands file of the older layout (one ``measured`` record for the whole file) in this
    one: that record becomes measurement 1, and every entry names it."""
    if "measurements" in bands or "measured" not in bands:
        return bands
    bands = dict(bands)
    record = {"id": 1, "runs": [e["name"] for e in bands["runs"]],
              "run_count": sum(len(e["seeds"]) for e in bands["runs"])} | bands.pop("measured")
    bands["measurements"] = [record]
    bands["runs"] = [e | {"measurement": 1} for e in bands["runs"]]
    return bands


def merged(old: dict[str, Any] | None, entries: Sequence[dict[str, Any]],
           record: dict[str, Any]) -> dict[str, Any]:
    """The bands file with ``entries`` (made in the measurement ``record``) in place of the old
    entries of the same names; the other handout runs' entries are kept, and what is no longer
    a handout run or no longer named by an entry is dropped."""
    by_name = {e["name"]: e for e in (old or {}).get("runs", [])}
    by_name.update({e["name"]: e for e in entries})
    names = [entry_name(spec) for spec in experiments.select_runs(["all"])]
    for name in by_name:
        if name not in names:
            print(f"dropped the entry {name}: no longer a handout run", flush=True)
    runs = [by_name[name] for name in names if name in by_name]
    used = {e["measurement"] for e in runs}
    measurements = [m for m in [*(old or {}).get("measurements", []), record]
                    if m["id"] in used]
    return {
        "about": ABOUT,
        "seeds": list(SEEDS),
        "measurements": measurements,
        "margin": {
            "rule": "band = [lo - m, hi + m] over the seeds, m = max(hi - lo, floor); see "
                    "research/make_bands.py",
            "success_floor": SUCCESS_FLOOR,
            "reward_floor": f"{REWARD_STANDARD_ERRORS:g} standard errors of a run's 50-epoch "
                            "mean total reward, the largest over the seeds",
            "first_epoch_floor": f"{FIRST_EPOCH_FRACTION:g} x the seeds' mean first epoch, "
                                 f"at least {FIRST_EPOCH_MIN}",
        },
        "runs": runs,
    }


def with_conclusions(bands: dict[str, Any]) -> dict[str, Any]:
    """The file with what follows from its numbers redone: each entry's ``not_checked`` reason
    and the 15-bit order."""
    runs = []
    for entry in bands["runs"]:
        entry = {k: v for k, v in entry.items() if k != "not_checked"}
        reason = not_checked_reason(entry)
        runs.append(entry | ({"not_checked": reason} if reason else {}))
    return bands | {"runs": runs, "order_15bits": order_entry(runs)}


# ---------------------------------------------------------------------------------------------
# The Markdown tables.

def markdown(bands: dict[str, Any]) -> str:
    """The text between the GENERATED markers of README.md and HOMEWORK.md: one row per
    handout run, in the handout's order, and why a run is not checked."""
    seeds = bands["seeds"]
    intro = (
        f"The ranges that runs of a correct solution fall in (seeds {seeds[0]} to {seeds[-1]}, "
        "widened by a margin); `python check_results.py` checks your runs against the same "
        "numbers, from `expected_results.json`, and `python experiments.py` prints the same "
        "numbers for your runs.")
    rows = [*textwrap.wrap(intro, 100), "",
            f"| run | problems | {HEADINGS['success']} | {HEADINGS['first_090']} "
            f"| {HEADINGS['reward']} |", "|---|---|---|---|---|"]
    notes = []
    entries = {(e["env"], e["num_bits"], e["num_epochs"], e["her_type"]): e
               for e in bands["runs"]}
    for spec in experiments.select_runs(["all"]):
        entry = entries.get((spec.env, spec.num_bits, spec.num_epochs, spec.her_type))
        size = f"{spec.num_bits} bits" if spec.env == "bit_flip" else "Sawyer reach"
        her = "no HER" if spec.her_type == "no_hindsight" else f"HER {spec.her_type}"
        label = f"{size}, {spec.num_epochs} epochs, {her}"
        measured = len(entry["seeds"]) if entry else 0
        if measured < check_results.MIN_SEEDS:
            cells = [f"not measured yet ({measured} of {len(seeds)} seeds)", "—", "—"]
        elif entry.get("not_checked"):
            cells = ["not checked (see below)", "—", "—"]
            notes.append(f"{label}: not checked. {entry['not_checked'][0].upper()}"
                         f"{entry['not_checked'][1:]}.")
        else:
            cells = [check_results.band_text(metric, entry["bands"][metric])
                     for metric in ("success", "first_090", "reward")]
        rows.append(f"| {label} | {', '.join(experiments.problems_of(spec))} | "
                    f"{' | '.join(cells)} |")
    for note in notes:
        rows += ["", *textwrap.wrap(note, 100)]
    return "\n".join(rows)


def write_docs(bands: dict[str, Any], docs: Sequence[Path] | None = None) -> None:
    block = markdown(bands)
    for path in DOCS if docs is None else docs:
        try:
            path.write_text(generated_docs.replace_block(path.read_text(), BLOCK, block))
        except ValueError as problem:
            fail(PROG, f"{path} {problem}")
        print(f"wrote the expected results into {path}")


def write_bands(bands: dict[str, Any], out: Path) -> None:
    out.write_text(json.dumps(bands, indent=2, ensure_ascii=False) + "\n")


# ---------------------------------------------------------------------------------------------
# The command line.

def run_seconds(run_dir: Path) -> tuple[float | None, str | None, str | None]:
    """A run's wall seconds, start and end, from its config.json."""
    provenance = (read_config(run_dir) or {}).get("provenance", {})
    started, ended = provenance.get("started"), provenance.get("ended")
    if not (started and ended):
        return None, started, ended
    seconds = (datetime.fromisoformat(ended) - datetime.fromisoformat(started)).total_seconds()
    return seconds, started, ended


def selected_specs(names: Sequence[str] | None) -> list[experiments.RunSpec]:
    """The handout runs (seed 42) named by problems (``3c``) or runs (``bit_flip_25bits_final``);
    every handout run for None."""
    specs = experiments.select_runs(["all"])
    if names is None:
        return specs
    runs = {entry_name(spec): spec for spec in specs}
    chosen: list[experiments.RunSpec] = []
    for name in names:
        if name in experiments.EXPERIMENTS:
            found = experiments.select_runs([name])
        elif name in runs:
            found = [runs[name]]
        else:
            fail(PROG, f"--only {name}: not a problem ({', '.join(experiments.EXPERIMENTS)}) "
                       f"or a handout run ({', '.join(runs)})")
        chosen += [spec for spec in found if spec not in chosen]
    return chosen


def run_missing(runs: Sequence[experiments.RunSpec], log_root: Path, workers: int) -> None:
    """Run the runs not done yet with the current code (``experiments.py``'s runner)."""
    done, to_run, conflicts = experiments.plan_runs(runs, log_root)
    if conflicts:
        fail(PROG, conflicts[0].message)
    print(f"{len(done)} runs done earlier, {len(to_run)} to run on {workers} workers",
          flush=True)
    results = experiments.Runner(log_root, workers).run_all(to_run)
    failed = [r for r in results if r.status != "done"]
    if failed:
        first = failed[0]
        fail(PROG, f"{first.run.name} {first.status}: "
                   f"{first.message.splitlines()[0] if first.message else ''}")


def build_parser() -> OneLineErrorParser:
    parser = OneLineErrorParser(
        prog=PROG,
        description="Run the handout runs over seeds 42-46 and write expected_results.json.",
    )
    parser.add_argument("--log_root", default="logs/bands", help="folder of the runs")
    parser.add_argument("--workers", type=integer_at_least(1), default=2,
                        help="main.py processes at once")
    parser.add_argument("--out", default=str(REPO / "expected_results.json"),
                        help="the bands file to write")
    parser.add_argument("--only", nargs="+", metavar="NAME",
                        help="make only these problems' or runs' entries and merge them into "
                             "--out, keeping the others")
    parser.add_argument("--no_run", action="store_true",
                        help="start no run: write the bands from the runs done in --log_root")
    parser.add_argument("--from_file", action="store_true",
                        help="read no run: redo the not-checked reasons, the 15-bit order and "
                             "the docs from the numbers in --out")
    parser.add_argument("--write_docs", action="store_true",
                        help="only regenerate the tables of README.md and HOMEWORK.md from --out")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    if args.write_docs or args.from_file:
        try:
            bands = check_results.load_bands(out)
        except check_results.CheckError as error:
            fail(PROG, str(error))
        if args.from_file:
            bands = with_conclusions(upgraded(bands))
            write_bands(bands, out)
            print(f"rewrote {out} from its own numbers")
        write_docs(bands)
        return 0
    start = time.perf_counter()
    log_root = Path(args.log_root)
    specs = selected_specs(args.only)
    runs = [experiments.RunSpec(s.env, s.num_bits, s.num_epochs, s.her_type, seed)
            for s in specs for seed in SEEDS]
    old = None
    if args.only:
        try:  # read first: a broken file is reported before hours of runs
            old = upgraded(check_results.load_bands(out))
        except check_results.CheckError as error:
            fail(PROG, f"{error}; --only merges into an existing bands file")
    if not args.no_run:
        run_missing(runs, log_root, args.workers)
    current = student_code_hashes()
    done = [run for run in runs if experiments.run_state(run, log_root, current)[0] == "done"]
    if not done:
        fail(PROG, f"no handout run done in {log_root}")
    number = max((m["id"] for m in (old or {}).get("measurements", [])), default=0) + 1
    record = measurement_record(number, done, log_root, args.workers,
                                shlex.join([PROG, *argv]))
    entries = []
    for spec in specs:
        seeds = {run.seed: log_root / run.name for run in done if run.setting == spec.setting}
        if seeds:
            entries.append(run_entry(spec, seeds, number))
    record["this_command_seconds"] = round(time.perf_counter() - start)
    bands = with_conclusions(merged(old, entries, record))
    write_bands(bands, out)
    print(f"wrote {out}: {len(entries)} runs, {len(done)} seeds in all; the runs took "
          f"{record['runs_elapsed_seconds']} s from first start to last end "
          f"({record['run_seconds_total']} s summed over runs, {args.workers} workers); "
          f"this command {record['this_command_seconds']} s")
    write_docs(bands)
    return 0


if __name__ == "__main__":
    sys.exit(main())

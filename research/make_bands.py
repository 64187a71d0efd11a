"""Make ``expected_results.json``, the bands of the self-check, from runs of the reference solution.

    python -m research.make_bands                 # run the 10 handout runs x seeds 42-46, write
    python -m research.make_bands --no_run        # write from the runs already in --log_root
    python -m research.make_bands --write_docs    # only regenerate the Markdown from the file

Runs every handout run (``experiments.py all``) for each seed into ``--log_root``, skipping those
done already with the current code, then reads each run's TensorBoard events with the same code
as ``check_results.py`` and writes, per run: the three numbers of every seed and the band a
correct solution is expected to fall in. Then it regenerates the tables between the
``<!-- BEGIN GENERATED expected_results -->`` and ``<!-- END GENERATED expected_results -->``
lines of README.md and HOMEWORK.md from the file. The file records the seeds, the package
versions, the machine and the time the runs took. Run it with the reference solution in
trainer.py and run_episode.py; never type numbers into the file. With ``--no_run`` a handout
run with fewer than 5 seeds done gets an entry from the seeds it has, which ``check_results.py``
shows but does not check (``check_results.MIN_SEEDS``).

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

import argparse
import os
import platform
import re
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
from main import OneLineErrorParser, integer_at_least
from run_records import package_versions, read_config, student_code_hashes

REPO = Path(__file__).resolve().parent.parent
SEEDS = tuple(range(42, 47))
DOCS = (REPO / "README.md", REPO / "HOMEWORK.md")
BEGIN = "<!-- BEGIN GENERATED expected_results -->"
END = "<!-- END GENERATED expected_results -->"
SUCCESS_FLOOR = 0.02
REWARD_STANDARD_ERRORS = 3.0
REWARD_MIN_FRACTION = 0.01
FIRST_EPOCH_FRACTION, FIRST_EPOCH_MIN = 0.10, 5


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
    limits = band(reached, floor, low_limit=check_results.WINDOW - 1, high_limit=num_epochs - 1)
    return {"low": int(limits["low"] // 1), "high": int(-(-limits["high"] // 1)), "never": never}


def reward_floor(run_dirs: Sequence[Path]) -> float:
    """Three standard errors of a run's 50-epoch mean total reward, the largest over the seeds:
    how much the mean moves with the episodes' random starts and goals alone; at least 1% of
    the mean."""
    from run_records import load_scalars

    errors, means = [], []
    for run_dir in run_dirs:
        _, values = load_scalars(run_dir)[check_results.REWARD]
        last = [float(v) for v in values[-check_results.LAST_EPOCHS:]]
        errors.append(statistics.pstdev(last) / len(last) ** 0.5)
        means.append(statistics.mean(last))
    return max(REWARD_STANDARD_ERRORS * max(errors),
               REWARD_MIN_FRACTION * abs(statistics.mean(means)))


def run_entry(spec: experiments.RunSpec, run_dirs: dict[int, Path]) -> dict[str, Any]:
    """The bands file's entry of one handout run, from the folders of its seeds (at least one)."""
    measured = {seed: check_results.metrics_of_folder(path) for seed, path in run_dirs.items()}
    steps = spec.num_bits if spec.env == "bit_flip" else 50
    worst = -16.0 * steps  # every episode fails: -1 at every step
    bands = {
        "success": band([m["success"] for m in measured.values()], SUCCESS_FLOOR, 0.0, 1.0),
        "reward": band([m["reward"] for m in measured.values()],
                       reward_floor(list(run_dirs.values())), worst, 0.0),
        "first_090": first_epoch_band([m["first_090"] for m in measured.values()],
                                      spec.num_epochs),
    }
    return {
        "name": spec.name.rsplit("_seed", 1)[0], "env": spec.env, "num_bits": spec.num_bits,
        "num_epochs": spec.num_epochs, "her_type": spec.her_type,
        "problems": experiments.problems_of(spec), "seeds": sorted(run_dirs),
        "measured": {str(seed): {k: (round(v, 4) if isinstance(v, float) else v)
                                 for k, v in m.items()} for seed, m in measured.items()},
        "bands": bands,
    }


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
# The Markdown tables.

def markdown(bands: dict[str, Any]) -> str:
    """The text between the GENERATED markers of README.md and HOMEWORK.md: one row per
    handout run, in the handout's order."""
    seeds = bands["seeds"]
    intro = (
        f"The ranges that runs of a correct solution fall in (seeds {seeds[0]} to {seeds[-1]}, "
        "widened by a margin); `python check_results.py` checks your runs against the same "
        "numbers, from `expected_results.json`. Success rate and total reward are averaged over "
        "the last 50 epochs; \"first epoch\" is the first epoch at which the success rate "
        "averaged over 50 epochs (that one and the 49 before it) reaches 0.9.")
    rows = [*textwrap.wrap(intro, 100), "",
            "| run | problems | success | first epoch | total reward |", "|---|---|---|---|---|"]
    entries = {(e["env"], e["num_bits"], e["num_epochs"], e["her_type"]): e
               for e in bands["runs"]}
    for spec in experiments.select_runs(["all"]):
        entry = entries.get((spec.env, spec.num_bits, spec.num_epochs, spec.her_type))
        size = f"{spec.num_bits} bits" if spec.env == "bit_flip" else "Sawyer reach"
        her = "no HER" if spec.her_type == "no_hindsight" else f"HER {spec.her_type}"
        measured = len(entry["seeds"]) if entry else 0
        if measured < check_results.MIN_SEEDS:
            cells = [f"not measured yet ({measured} of {len(seeds)} seeds)", "—", "—"]
        else:
            cells = [check_results.band_text(metric, entry["bands"][metric])
                     for metric in ("success", "first_090", "reward")]
        rows.append(f"| {size}, {spec.num_epochs} epochs, {her} | "
                    f"{', '.join(experiments.problems_of(spec))} | {' | '.join(cells)} |")
    return "\n".join(rows)


def replace_block(text: str, block: str, path: Path) -> str:
    pattern = re.compile(rf"^{re.escape(BEGIN)}\n.*?^{re.escape(END)}$", re.DOTALL | re.MULTILINE)
    if len(pattern.findall(text)) != 1:
        raise SystemExit(f"make_bands: error: {path} needs exactly one pair of lines {BEGIN} "
                         f"and {END}")
    return pattern.sub(lambda _: f"{BEGIN}\n{block}\n{END}", text)


def generated_block(text: str) -> str | None:
    """The text between the markers of a Markdown file, or None without them."""
    match = re.search(rf"^{re.escape(BEGIN)}\n(.*?)\n^{re.escape(END)}$", text,
                      re.DOTALL | re.MULTILINE)
    return match.group(1) if match else None


def write_docs(bands: dict[str, Any], docs: Sequence[Path] = DOCS) -> None:
    block = markdown(bands)
    for path in docs:
        path.write_text(replace_block(path.read_text(), block, path))
        print(f"wrote the expected results into {path}")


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


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(
        prog="python -m research.make_bands",
        description="Run the handout runs over seeds 42-46 and write expected_results.json.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--log_root", default="logs/bands", help="folder of the runs")
    parser.add_argument("--workers", type=integer_at_least(1), default=2,
                        help="main.py processes at once")
    parser.add_argument("--out", default=str(REPO / "expected_results.json"),
                        help="the bands file to write")
    parser.add_argument("--no_run", action="store_true",
                        help="start no run: write the bands from the runs done in --log_root")
    parser.add_argument("--write_docs", action="store_true",
                        help="only regenerate the tables of README.md and HOMEWORK.md from --out")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    import json

    args = build_parser().parse_args(argv)
    out = Path(args.out)
    if args.write_docs:
        write_docs(check_results.load_bands(out))
        return 0
    start = time.perf_counter()
    log_root = Path(args.log_root)
    specs = experiments.select_runs(["all"])
    runs = [experiments.RunSpec(s.env, s.num_bits, s.num_epochs, s.her_type, seed)
            for s in specs for seed in SEEDS]
    if not args.no_run:
        done, to_run, conflicts = experiments.plan_runs(runs, log_root)
        if conflicts:
            raise SystemExit(f"make_bands: error: {conflicts[0].message}")
        print(f"{len(done)} runs done earlier, {len(to_run)} to run on {args.workers} workers",
              flush=True)
        results = experiments.Runner(log_root, args.workers).run_all(to_run)
        failed = [r for r in results if r.status != "done"]
        if failed:
            raise SystemExit(f"make_bands: error: {failed[0].run.name} {failed[0].status}: "
                             f"{failed[0].message.splitlines()[0] if failed[0].message else ''}")
    current = student_code_hashes()
    done = [run for run in runs if experiments.run_state(run, log_root, current)[0] == "done"]
    if not done:
        raise SystemExit(f"make_bands: error: no handout run done in {log_root}")
    entries = []
    for spec in specs:
        seeds = {run.seed: log_root / run.name for run in done if run.setting == spec.setting}
        if seeds:
            entries.append(run_entry(spec, seeds))
    times = [run_seconds(log_root / run.name) for run in done]
    starts = [t[1] for t in times if t[1]]
    ends = [t[2] for t in times if t[2]]
    bands = {
        "about": "Bands of the handout runs for check_results.py, made by python -m "
                 "research.make_bands from runs of the reference solution; never edit by hand.",
        "seeds": list(SEEDS),
        "measured": {
            "packages": package_versions(),
            "platform": f"{platform.system()} {platform.machine()}, {os.cpu_count()} CPUs",
            "student_code": student_code_hashes(),
            "workers": args.workers,
            "runs_started": min(starts), "runs_ended": max(ends),
            "runs_elapsed_seconds": round((datetime.fromisoformat(max(ends))
                                           - datetime.fromisoformat(min(starts))
                                           ).total_seconds()),
            "run_seconds_total": round(sum(t[0] for t in times if t[0] is not None)),
            "this_command_seconds": None,
        },
        "margin": {
            "rule": "band = [lo - m, hi + m] over the seeds, m = max(hi - lo, floor); see "
                    "research/make_bands.py",
            "success_floor": SUCCESS_FLOOR,
            "reward_floor": f"{REWARD_STANDARD_ERRORS:g} standard errors of a run's 50-epoch "
                            "mean total reward, the largest over the seeds",
            "first_epoch_floor": f"{FIRST_EPOCH_FRACTION:g} x the seeds' mean first epoch, "
                                 f"at least {FIRST_EPOCH_MIN}",
        },
        "runs": entries,
        "order_15bits": order_entry(entries),
    }
    bands["measured"]["this_command_seconds"] = round(time.perf_counter() - start)
    out.write_text(json.dumps(bands, indent=2, ensure_ascii=False) + "\n")
    measured = bands["measured"]
    print(f"wrote {out}: {len(entries)} runs, {len(done)} seeds in all; the runs took "
          f"{measured['runs_elapsed_seconds']} s from first start to last end "
          f"({measured['run_seconds_total']} s summed over runs, {args.workers} workers); "
          f"this command {measured['this_command_seconds']} s")
    write_docs(bands)
    return 0


if __name__ == "__main__":
    sys.exit(main())

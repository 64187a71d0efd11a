"""The HER paper's scaling result: success rate against the number of bits, with and without HER.

    python -m research.scaling_study               # n = 5 ... 50; no HER, final, future; seed 42
    python -m research.scaling_study --seeds 3     # seeds 42, 43, 44: the figure shows their spread
    python -m research.scaling_study --bits 10 30 --dry_run

Every run is ``main.py`` with the assignment's defaults (``config.TrainConfig``); only the
number of epochs grows with n: max(250, 30 n). The
runs go to ``--log_root`` (default ``logs/scaling``) and, as with ``experiments.py``, finished
runs are skipped when the command is run again. At the end it prints a table and writes
``scaling.png`` and ``scaling.pdf``: the success rate over each run's last 50 epochs against n,
one line per HER type (mean over seeds, band from the lowest to the highest seed).
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from command_line import OneLineErrorParser, integer_at_least
from experiments import (
    FIRST_SEED,
    Runner,
    RunResult,
    RunSpec,
    main_command,
    plan_runs,
    summary_table,
)
from plot_results import COLORS, FONT_SIZE, LABELS

DEFAULT_BITS = (5, 10, 15, 20, 25, 30, 40, 50)
HER_TYPES = ("no_hindsight", "final", "future")


def epochs_for(num_bits: int) -> int:
    """Epochs for n bits: more bits need more episodes before HER's curve levels off."""
    return max(250, 30 * num_bits)


def scaling_runs(bits: Sequence[int], num_seeds: int) -> list[RunSpec]:
    return [RunSpec("bit_flip", n, epochs_for(n), her_type, FIRST_SEED + offset)
            for n in bits for her_type in HER_TYPES for offset in range(num_seeds)]


def final_success(results: Sequence[RunResult]) -> dict[str, dict[int, list[float]]]:
    """``{her_type: {num_bits: [success over the last 50 epochs, one per seed]}}``."""
    table: dict[str, dict[int, list[float]]] = {}
    for result in results:
        if result.metrics is not None:
            runs = table.setdefault(result.run.her_type, {})
            runs.setdefault(result.run.num_bits, []).append(result.metrics.success)
    return table


def plot_scaling(success: dict[str, dict[int, list[float]]]) -> Figure:
    """Success against n, one line per HER type; the band spans the seeds."""
    figure = Figure(figsize=(6.4, 4.0), layout="constrained")
    FigureCanvasAgg(figure)
    ax = figure.subplots()
    several = False
    for her_type in HER_TYPES:
        if her_type not in success:
            continue
        bits = sorted(success[her_type])
        values = [np.array(success[her_type][n]) for n in bits]
        mean = [v.mean() for v in values]
        color = COLORS.get(her_type)
        ax.plot(bits, mean, marker="o", color=color, linewidth=1.5, gid=her_type,
                label=LABELS.get(her_type, her_type))
        if any(len(v) > 1 for v in values):
            several = True
            ax.fill_between(bits, [v.min() for v in values], [v.max() for v in values],
                            color=color, alpha=0.2, linewidth=0)
    ax.set_xlabel("number of bits n", fontsize=FONT_SIZE + 1)
    ax.set_ylabel("success rate, last 50 epochs", fontsize=FONT_SIZE + 1)
    ax.set_ylim(-0.03, 1.03)
    ax.tick_params(labelsize=FONT_SIZE)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=FONT_SIZE, frameon=False)
    how = "mean over seeds, band: lowest to highest seed" if several else "one seed"
    figure.suptitle(f"Bit flipping: DQN with and without HER ({how})\n"
                    "epochs = max(250, 30 n); otherwise the assignment's defaults",
                    fontsize=FONT_SIZE + 1)
    return figure


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(
        prog="python -m research.scaling_study",
        description="Success rate against the number of bits, with and without HER.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--bits", type=integer_at_least(1), nargs="+", default=DEFAULT_BITS,
                        help="numbers of bits to train on")
    parser.add_argument("--seeds", type=integer_at_least(1), default=1,
                        help=f"seeds per run: {FIRST_SEED}, {FIRST_SEED + 1}, ...")
    parser.add_argument("--workers", type=integer_at_least(1), default=os.cpu_count() or 1,
                        help="main.py processes running at once")
    parser.add_argument("--log_root", default="logs/scaling", help="folder of the run folders")
    parser.add_argument("--out", default="research/figures", help="folder for scaling.png and .pdf")
    parser.add_argument("--dry_run", action="store_true",
                        help="print the main.py commands and run nothing")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    runs = scaling_runs(sorted(set(args.bits)), args.seeds)
    log_root = Path(args.log_root)
    if args.dry_run:
        for run in runs:
            print(shlex.join(main_command(run, str(log_root))))
        return 0

    finished, to_run, conflicts = plan_runs(runs, log_root)
    print(f"{len(runs)} runs: {len(finished)} finished earlier, {len(to_run)} to run; "
          f"logs in {log_root}", flush=True)

    start = time.perf_counter()
    try:
        results = Runner(log_root, args.workers).run_all(to_run)
    except KeyboardInterrupt:
        print("\ninterrupted: run the same command again to finish", file=sys.stderr)
        return 130
    wall = time.perf_counter() - start
    results += finished + conflicts
    failed = [r for r in results if r.status == "failed"]
    for result in failed:
        print(f"\nFAILED {result.run.name}: {result.message}", file=sys.stderr)

    print(f"\n{summary_table(results)}\n")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figure = plot_scaling(final_success(results))
    for suffix in (".png", ".pdf"):
        figure.savefig(out / f"scaling{suffix}", dpi=150)
    print(f"{len(to_run)} runs in {wall:.0f} s wall with {args.workers} workers; "
          f"wrote {out / 'scaling.png'} and {out / 'scaling.pdf'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

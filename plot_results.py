"""Plot learning curves from main.py's run folders: one PNG and one PDF per problem.

    python plot_results.py                                   # every run under logs/
    python plot_results.py --log_root logs/experiments       # only the runs of experiments.py
    python plot_results.py --runs logs/experiments/bit_flip_6bits_final_seed42
    python plot_results.py --out my_figures --smooth 10

A run folder is one that main.py wrote: ``config.json`` and a TensorBoard event file. For each
configuration (the flags but the seed) and seed, the newest run that completed with the current
``trainer.py`` and ``run_episode.py`` is plotted, and only that one: a line on stderr names each
run left out and why (stale: made with other code in those files; crashed; unfinished; an older
run of the same seed). Runs are grouped into problems by their environment, number of bits and
number of epochs; each problem's figure has two panels, ``eval_metrics/success_rate`` and
``eval_metrics/total_reward`` against the epoch, with one curve per HER type (and per other
flags, if you changed any). A curve is the mean over the seeds, and the shaded band around it
spans the lowest to the highest seed at each epoch. Bit-flip panels also show the best total
reward a policy can expect and the total when every episode fails. Figures are sized for a
report page: 6.4 inches wide, text at 10 points or more.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from command_line import OneLineErrorParser, fail, integer_at_least
from config import DEFAULTS, HER_TYPES
from experiments import DEFAULT_LOG_ROOT, EXPERIMENTS, no_such_folder
from run_metrics import (
    REWARD_TAG,
    SUCCESS_TAG,
    choose_runs,
    find_run_folders,
    load_scalars,
    other_flags,
)

PANELS = ((SUCCESS_TAG, "success rate"), (REWARD_TAG, "total reward"))
LABELS = {"no_hindsight": "no HER", "final": "HER final", "random": "HER random",
          "future": "HER future"}
COLORS = {"no_hindsight": "tab:gray", "final": "tab:blue", "random": "tab:orange",
          "future": "tab:green"}
FONT_SIZE = 10  # the smallest text in a figure, in points, at the figure's own size
FIGURE_SIZE = (6.4, 6.0)  # inches: about the text width of a report page


class PlotError(Exception):
    """A problem with the input folders, reported on one line."""


@dataclass
class Run:
    """One run folder: its flags and its logged scalars, ``tag -> (epochs, values)``."""

    path: Path
    config: dict[str, Any]
    scalars: dict[str, tuple[np.ndarray, np.ndarray]]

    @property
    def her_type(self) -> str:
        return self.config["her_type"]

    @property
    def curve(self) -> str:
        """The curve the run belongs to: its HER type, and the flags it sets unlike main.py's
        defaults (other than the seed and the folders), e.g. ``final, lr=0.01``."""
        return ", ".join([self.her_type, *other_flags(self.config)])


@dataclass
class Curve:
    """One HER type's curve of one tag: the mean over its runs (seeds) and their range."""

    epochs: np.ndarray
    mean: np.ndarray
    low: np.ndarray  # the lowest seed at each epoch
    high: np.ndarray  # the highest seed at each epoch
    num_runs: int


# ---------------------------------------------------------------------------------------------
# Reading run folders.

def load_run(run_dir: Path) -> Run:
    """Read ``config.json`` and every scalar of the run's TensorBoard event files."""
    try:
        config = json.loads((run_dir / "config.json").read_text())
    except (OSError, ValueError) as error:
        raise PlotError(f"{run_dir}: cannot read config.json ({error})") from None
    missing = [key for key in ("env", "her_type", "num_epochs") if key not in config]
    if missing:
        raise PlotError(f"{run_dir}: config.json lacks {', '.join(missing)}; "
                        "is it a main.py run folder?")
    scalars = load_scalars(run_dir)
    absent = [tag for tag, _ in PANELS if tag not in scalars]
    if absent:
        raise PlotError(f"{run_dir}: no {' or '.join(absent)} in its TensorBoard events "
                        "(did the run stop before its first epoch?)")
    return Run(run_dir, config, scalars)


def problem_key(config: dict[str, Any]) -> tuple[str, int | None, int]:
    """The problem a run belongs to: (env, num_bits or None, num_epochs)."""
    num_bits = config.get("num_bits") if config["env"] == "bit_flip" else None
    return config["env"], num_bits, config["num_epochs"]


def group_runs(runs: Sequence[Run]) -> dict[tuple[str, int | None, int], dict[str, list[Run]]]:
    """``{problem: {curve: runs}}``, problems sorted, curves in the handout's order of HER types.

    A curve is a HER type, with the flags changed from main.py's defaults if any (``Run.curve``).
    """
    problems: dict[tuple[str, int | None, int], dict[str, list[Run]]] = {}
    for run in runs:
        problems.setdefault(problem_key(run.config), {}).setdefault(run.curve, []).append(run)
    return {
        key: {curve: problems[key][curve] for curve in sorted(problems[key], key=curve_order)}
        for key in sorted(problems, key=lambda k: (k[0], k[1] or 0, k[2]))
    }


def curve_order(curve: str) -> tuple[int, str]:
    her_type = curve.split(",")[0]
    return (HER_TYPES.index(her_type) if her_type in HER_TYPES else len(HER_TYPES), curve)


# ---------------------------------------------------------------------------------------------
# Curves and reference lines.

def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over ``window`` points (fewer at the start); 1 leaves it as is."""
    if window <= 1:
        return values
    sums = np.cumsum(np.insert(values.astype(float), 0, 0.0))
    counts = np.minimum(np.arange(1, len(values) + 1), window)
    ends = np.arange(1, len(values) + 1)
    return (sums[ends] - sums[ends - counts]) / counts


def seed_curve(runs: Sequence[Run], tag: str, window: int = 1) -> Curve:
    """Mean, min and max over ``runs`` at the epochs all of them logged.

    Each run is smoothed first; runs cut short (interrupted) limit the curve to their epochs.
    """
    common = set(runs[0].scalars[tag][0].tolist())
    for run in runs[1:]:
        common &= set(run.scalars[tag][0].tolist())
    epochs = np.array(sorted(common))
    rows = []
    for run in runs:
        steps, values = run.scalars[tag]
        keep = np.isin(steps, epochs)
        rows.append(smooth(values[keep][np.argsort(steps[keep])], window))
    stacked = np.vstack(rows)
    return Curve(epochs, stacked.mean(axis=0), stacked.min(axis=0), stacked.max(axis=0),
                 len(runs))


def optimal_total_reward(num_bits: int, num_episodes: int = DEFAULTS.num_episodes) -> float:
    """The best total reward a policy can expect over ``num_episodes`` bit-flip episodes.

    Start and goal are uniform with goal != start, so the number k of wrong bits is
    Binomial(n, 1/2) given k >= 1, with mean (n/2) / (1 - 2^-n). The best policy flips each
    wrong bit once: k steps, all rewarded -1 except the last (goal reached, episode over), so an
    episode returns -(k - 1). (The 2021 environment also drew goal == start, whose best episode
    returns -1; that is why its 6-bit optimum, -32.5, is a little above ours, -32.76.)
    """
    expected_wrong_bits = (num_bits / 2) / (1 - 2.0 ** -num_bits)
    return -num_episodes * (expected_wrong_bits - 1)


def failure_total_reward(steps_per_episode: int,
                         num_episodes: int = DEFAULTS.num_episodes) -> float:
    """The total reward when no episode reaches its goal: -1 at every step of every episode."""
    return -float(num_episodes * steps_per_episode)


# ---------------------------------------------------------------------------------------------
# Figures.

def problem_title(key: tuple[str, int | None, int]) -> str:
    """The figure's title: the setting, and the handout problems it is (if any)."""
    env, num_bits, num_epochs = key
    setting = f"Bit flipping, {num_bits} bits" if env == "bit_flip" else "Sawyer reach"
    problems = [name for name, runs in EXPERIMENTS.items()
                if {(r.env, r.num_bits, r.num_epochs) for r in runs} == {key}]
    if not problems:
        return f"{setting}, {num_epochs} epochs (no handout problem)"
    label = f"problem{'s' if len(problems) > 1 else ''} {', '.join(problems)}"
    return f"{setting}, {num_epochs} epochs ({label})"


def file_stem(key: tuple[str, int | None, int]) -> str:
    env, num_bits, num_epochs = key
    bits = f"_{num_bits}bits" if env == "bit_flip" else ""
    return f"{env}{bits}_{num_epochs}epochs"


def plot_problem(key: tuple[str, int | None, int], runs_by_her: dict[str, list[Run]],
                 window: int = 1) -> tuple[Figure, dict[str, dict[str, Curve]]]:
    """Draw one problem's figure; return it with the plotted curves, ``{tag: {her_type: curve}}``.

    Curve lines carry the HER type as their gid and reference lines the gid ``"reference"``,
    so a caller (or a test) can tell them apart.
    """
    figure = Figure(figsize=FIGURE_SIZE, layout="constrained")
    FigureCanvasAgg(figure)  # the Agg backend, without pyplot's global state
    axes = figure.subplots(2, 1, sharex=True)
    curves: dict[str, dict[str, Curve]] = {tag: {} for tag, _ in PANELS}
    for ax, (tag, ylabel) in zip(axes, PANELS, strict=True):
        for name, runs in runs_by_her.items():
            curve = seed_curve(runs, tag, window)
            curves[tag][name] = curve
            her_type, _, changed = name.partition(", ")
            color = COLORS.get(her_type) if not changed else None  # variants: the next colour
            seeds = f"{curve.num_runs} seed{'s' if curve.num_runs > 1 else ''}"
            label = LABELS.get(her_type, her_type) + (f", {changed}" if changed else "")
            ax.plot(curve.epochs, curve.mean, color=color, linewidth=1.5, gid=name,
                    label=f"{label} ({seeds})")
            if curve.num_runs > 1:
                ax.fill_between(curve.epochs, curve.low, curve.high, color=color, alpha=0.2,
                                linewidth=0)
        ax.set_ylabel(ylabel, fontsize=FONT_SIZE + 1)
        ax.tick_params(labelsize=FONT_SIZE)
        ax.grid(alpha=0.3)
    config = next(iter(runs_by_her.values()))[0].config
    axes[0].set_ylim(-0.03, 1.03)
    num_episodes = config.get("num_episodes", DEFAULTS.num_episodes)
    axes[1].set_ylabel(f"total reward of {num_episodes} episodes", fontsize=FONT_SIZE + 1)
    axes[1].set_xlabel("epoch", fontsize=FONT_SIZE + 1)

    if key[0] == "bit_flip":
        steps = config.get("steps_per_episode", key[1])
        best = optimal_total_reward(key[1], num_episodes)
        worst = failure_total_reward(steps, num_episodes)
        axes[1].axhline(best, color="black", linestyle="--", linewidth=1, gid="reference",
                        label=f"optimal policy ({best:.1f})")
        axes[1].axhline(worst, color="tab:red", linestyle=":", linewidth=1.2, gid="reference",
                        label=f"every episode fails ({worst:.0f})")
    # One legend below both panels: the colours are the same in both.
    handles = axes[0].get_lines() + [line for line in axes[1].get_lines()
                                     if line.get_gid() == "reference"]
    figure.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 2),
                  fontsize=FONT_SIZE, frameon=False)
    several = any(curve.num_runs > 1 for curve in curves[PANELS[0][0]].values())
    how = "line: mean over seeds, band: lowest to highest seed" if several else "one seed per curve"
    if window > 1:
        how += f"; {window}-epoch moving average"
    figure.suptitle(f"{problem_title(key)}\n{how}", fontsize=FONT_SIZE + 1)
    return figure, curves


def make_figures(runs: Sequence[Run], out_dir: Path, window: int = 1) -> list[Path]:
    """Write ``<problem>.png`` and ``<problem>.pdf`` into ``out_dir``; return their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for key, runs_by_her in group_runs(runs).items():
        figure, _ = plot_problem(key, runs_by_her, window)
        for suffix in (".png", ".pdf"):
            path = out_dir / f"{file_stem(key)}{suffix}"
            figure.savefig(path, dpi=150)
            written.append(path)
    return written


# ---------------------------------------------------------------------------------------------
# The command line.

def collect_runs(folders: Sequence[str], any_code: bool = False) -> list[Run]:
    """The runs to plot in ``folders``, each a run folder or a folder of them.

    Per configuration and seed, the newest run that completed with the current student code
    (with ``any_code``: with any code); a line on stderr names each run left out and why. A
    chosen run without logged scalars is an error if named directly, else skipped with a
    warning. No run to plot at all is an error.
    """
    paths: list[Path] = []
    for name in folders:
        folder = Path(name)
        if not folder.is_dir():
            raise PlotError(no_such_folder(folder))
        paths += [path for path in find_run_folders(folder) if path not in paths]
    if not paths:
        raise PlotError(f"no run folders (folders with a config.json) in {', '.join(folders)}; "
                        f"python experiments.py all writes them into {DEFAULT_LOG_ROOT}/")
    chosen, left_out = choose_runs(paths, any_code=any_code)
    for run in left_out:
        print(f"left out {run.path}: {run.reason}", file=sys.stderr)
    runs = []
    for record in chosen:
        try:
            runs.append(load_run(record.path))
        except PlotError as error:
            if str(record.path) in folders:
                raise
            print(f"warning: skipping {error}", file=sys.stderr)
    if not runs:
        why = f" ({len(left_out)} left out, see above)" if left_out else ""
        hint = "; --any_code plots runs of other code" if not any_code and left_out else ""
        raise PlotError(f"no complete run with logged epochs to plot in {', '.join(folders)}"
                        f"{why}{hint}")
    return runs


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(
        prog="plot_results.py",
        description="Plot success rate and total reward of main.py runs, one figure per problem.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--log_root", default="logs",
                        help="plot the runs in every folder under this one (main.py's and "
                             "experiments.py's runs are both under logs/)")
    parser.add_argument("--runs", nargs="+", metavar="DIR",
                        help="plot these run folders (or folders of them) instead of --log_root")
    parser.add_argument("--out", default="report", help="folder the PNG and PDF files go into")
    parser.add_argument("--smooth", type=integer_at_least(1), default=1, metavar="N",
                        help="average each curve over the last N epochs (1: as logged)")
    parser.add_argument("--any_code", action="store_true",
                        help="also plot runs made with other versions of trainer.py and "
                             "run_episode.py (still one run per configuration and seed)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        runs = collect_runs(args.runs or [args.log_root], args.any_code)
        written = make_figures(runs, Path(args.out), args.smooth)
    except PlotError as error:
        fail("plot_results.py", str(error))
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())

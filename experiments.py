"""Run the handout's experiments by problem name, several at a time, resuming after interruptions.

    python experiments.py 3b                # problem 3b: 15 bits, no HER and HER final
    python experiments.py 3a 3d --seeds 3   # seeds 42, 43 and 44 of every run of 3a and 3d
    python experiments.py all --dry_run     # print the main.py commands, run nothing
    python experiments.py all --status      # each run: done, stale, crashed, unfinished, missing
    python experiments.py all --check       # run what is missing or stale, then check_results.py

Every run is one ``main.py`` process writing its own folder under ``--log_root``, with a fixed
``--run_name`` such as ``bit_flip_15bits_final_seed42``, so running the same command again finds
the same folders. A run that completed with the current ``trainer.py`` and ``run_episode.py`` is
done and is skipped. Any other folder of that name is deleted and its run starts over, with one
line saying why: it is stale (it completed with other code in those files: you changed them
since), it crashed, or it did not finish. ``--force`` reruns every run. A run that fails is
reported with the end of its error output and the other runs go on. At the end a table gives,
for each run, the numbers ``check_results.py`` checks (``run_metrics``: the success rate and
total reward averaged over its last 50 epochs, mean ± std over seeds, and the first epoch whose
50-epoch mean success rate reaches 0.9) and its wall time. Make the figures with
``plot_results.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from command_line import OneLineErrorParser, integer_at_least
from config import DEFAULTS, HER_TYPES, TrainConfig
from run_metrics import HEADINGS, LAST_EPOCHS, RunMetrics, classify, metrics_of_folder
from run_records import read_config, student_code_hashes

REPO = Path(__file__).resolve().parent
DEFAULT_LOG_ROOT = "logs/experiments"
FIRST_SEED = DEFAULTS.random_seed  # main.py's default seed; --seeds N adds 43, 44, ...
WHERE_RUNS_ARE = (f"experiments.py writes its runs into {DEFAULT_LOG_ROOT}/<run name>, "
                  f"main.py into {DEFAULTS.log_dir}/<run name> unless --log_dir says otherwise")
MARKER = "experiment.json"  # written into a run folder when its run finished: command, wall time


@dataclass(frozen=True)
class RunSpec:
    """One ``main.py`` run: what the handout's command sets, plus the seed."""

    env: str  # "bit_flip" or "sawyer_reach"
    num_bits: int | None  # bit flip only; None for sawyer_reach
    num_epochs: int
    her_type: str
    seed: int = FIRST_SEED

    @property
    def name(self) -> str:
        """The run folder's name: the one main.py would choose for these flags."""
        return TrainConfig(env=self.env, num_bits=self.num_bits, num_epochs=self.num_epochs,
                           her_type=self.her_type, random_seed=self.seed).run_name_or_default()

    @property
    def setting(self) -> RunSpec:
        """The same run without its seed: the runs the summary averages over."""
        return RunSpec(self.env, self.num_bits, self.num_epochs, self.her_type, seed=-1)

    def describe(self) -> str:
        """A short name for tables, e.g. ``bit_flip 15 bits, 500 epochs, final``."""
        size = f" {self.num_bits} bits," if self.env == "bit_flip" else ""
        return f"{self.env}{size} {self.num_epochs} epochs, {self.her_type}"

    def flags(self) -> list[str]:
        """The handout's flags for this run, in the handout's order."""
        flags = ["--env", self.env]
        if self.env == "bit_flip":
            flags += ["--num_bits", str(self.num_bits)]
        return flags + ["--num_epochs", str(self.num_epochs), "--her_type", self.her_type]

    def estimated_cost(self) -> int:
        """Environment steps the run takes: a proxy for its run time, to start long runs first."""
        config = TrainConfig(env=self.env, num_bits=self.num_bits)
        return self.num_epochs * config.steps_per_episode()


def bit_flip(num_bits: int, num_epochs: int, *her_types: str) -> list[RunSpec]:
    return [RunSpec("bit_flip", num_bits, num_epochs, her_type) for her_type in her_types]


# The handout's problems, each the list of its main.py runs (seed 42).
EXPERIMENTS: dict[str, list[RunSpec]] = {
    "1": bit_flip(6, 250, "no_hindsight"),
    "3a": bit_flip(6, 250, "no_hindsight", "final"),
    "3b": bit_flip(15, 500, "no_hindsight", "final"),
    "3c": bit_flip(25, 1000, "no_hindsight", "final"),
    "3d": bit_flip(15, 500, "no_hindsight", "final", "random", "future"),
    "4": [RunSpec("sawyer_reach", None, 1000, her_type) for her_type in ("no_hindsight", "final")],
}
assert all(run.her_type in HER_TYPES for runs in EXPERIMENTS.values() for run in runs)
NAMES = (*EXPERIMENTS, "all")


def select_runs(names: Sequence[str], num_seeds: int = 1) -> list[RunSpec]:
    """The runs of the named problems, each distinct run once, in handout order, seeds together.

    3b and 3d share two runs and problem 1 is 3a's first run: they are listed (and run) once.
    """
    if "all" in names:
        names = list(EXPERIMENTS)
    settings: list[RunSpec] = []
    for name in names:
        settings += [run for run in EXPERIMENTS[name] if run not in settings]
    return [
        RunSpec(run.env, run.num_bits, run.num_epochs, run.her_type, FIRST_SEED + offset)
        for run in settings
        for offset in range(num_seeds)
    ]


def problems_of(run: RunSpec) -> list[str]:
    """The handout problems that include this run (whatever its seed)."""
    return [name for name, runs in EXPERIMENTS.items() if run.setting in
            [other.setting for other in runs]]


def no_such_folder(path: Path) -> str:
    """The error for a folder of runs that does not exist, saying where the runs are."""
    guess = Path(DEFAULT_LOG_ROOT) / path.name
    if path.name and guess.is_dir() and guess.resolve() != path.resolve():
        return f"no such folder: {path}; did you mean {guess}? ({WHERE_RUNS_ARE})"
    return f"no such folder: {path} ({WHERE_RUNS_ARE})"


def main_script() -> str:
    """How to name main.py on the command line: relative when running from the repository."""
    return "main.py" if Path.cwd().resolve() == REPO else str(REPO / "main.py")


def main_command(run: RunSpec, log_root: str, python: str = "python") -> list[str]:
    """The ``main.py`` command line of ``run``, writing to ``<log_root>/<run.name>``."""
    return [python, main_script(), *run.flags(), "--random_seed", str(run.seed),
            "--log_dir", log_root, "--run_name", run.name]


# ---------------------------------------------------------------------------------------------
# Which runs are done: config.json records how each run ended and with which code.

def matches(run: RunSpec, flags: dict[str, Any]) -> bool:
    """Whether a run folder's saved flags are those of ``run``."""
    same = (flags.get("env"), flags.get("num_epochs"), flags.get("her_type"),
            flags.get("random_seed")) == (run.env, run.num_epochs, run.her_type, run.seed)
    return same and (run.env != "bit_flip" or flags.get("num_bits") == run.num_bits)


STATES = ("done", "stale", "crashed", "unfinished", "missing", "conflict")


def run_state(run: RunSpec, log_root: Path, current: dict[str, str] | None = None
              ) -> tuple[str, str]:
    """``(state, why)``, the state one of ``STATES``, for the folder of ``run``.

    ``"done"``: complete, made with the student code ``current`` (default: this folder's).
    ``"stale"``: complete, made with other student code. ``"conflict"``: the path holds a
    *finished* run with other flags (a main.py run by hand with the same --run_name), or is not a
    folder; it is not ours to delete.
    """
    run_dir = log_root / run.name
    if not run_dir.exists():
        return "missing", ""
    if not run_dir.is_dir():
        return "conflict", f"{run_dir} is not a folder"
    config = read_config(run_dir)
    if config is None:
        return "unfinished", "it has no readable config.json"
    record = classify(run_dir, config, student_code_hashes() if current is None else current)
    if not matches(run, config):
        if record.state in ("current", "stale"):
            return "conflict", f"{run_dir} holds a finished run with other flags"
        return "unfinished", record.reason
    if record.state == "current":
        return "done", ""
    return record.state, record.reason


def plan_runs(runs: Sequence[RunSpec], log_root: Path, force: bool = False
              ) -> tuple[list[RunResult], list[RunSpec], list[RunResult]]:
    """Sort ``runs`` into those done earlier, those to run, and conflicts (as failures).

    The folder of a run to redo (stale, crashed, unfinished, or any with ``force``) is deleted,
    with one line saying why, so that the run starts over under its own name.
    """
    current = student_code_hashes()
    finished, to_run, conflicts = [], [], []
    for run in runs:
        state, why = run_state(run, log_root, current)
        if state == "done" and not force:
            run_dir = log_root / run.name
            finished.append(RunResult(run, "skipped", load_wall_seconds(run_dir),
                                      metrics=load_metrics(run_dir)))
        elif state == "conflict":
            conflicts.append(RunResult(run, "failed", message=(
                f"{why}; move it away or choose another --log_root")))
        else:
            if state != "missing":
                print(f"rerunning {run.name}: {'--force' if state == 'done' else why}",
                      flush=True)
                shutil.rmtree(log_root / run.name)
            to_run.append(run)
    return finished, to_run, conflicts


def status_table(runs: Sequence[RunSpec], log_root: Path) -> str:
    """A Markdown table of each run's state and why, in the order given."""
    current = student_code_hashes()
    rows = ["| run | seed | problems | state | why |", "|---|---|---|---|---|"]
    for run in runs:
        state, why = run_state(run, log_root, current)
        rows.append(f"| {run.describe()} | {run.seed} | {', '.join(problems_of(run))} | {state} "
                    f"| {why or '—'} |")
    return "\n".join(rows)


# ---------------------------------------------------------------------------------------------
# Running: a pool of worker threads, each waiting on one main.py process at a time.

@dataclass
class RunResult:
    run: RunSpec
    status: str  # "done", "skipped" (finished earlier), "failed" or "interrupted"
    wall_seconds: float | None = None  # None if unknown: a finished folder without a marker
    message: str = ""  # why it failed: exit status and the end of its stderr
    metrics: RunMetrics | None = None  # of its logged scalars, if it finished


class Runner:
    """Runs ``main.py`` processes, at most ``workers`` at once; Ctrl-C stops all of them."""

    def __init__(self, log_root: Path, workers: int, python: str = sys.executable) -> None:
        self.log_root = log_root
        self.workers = workers
        self.python = python
        self._lock = threading.Lock()
        self._processes: set[subprocess.Popen] = set()
        self._stopping = False

    def run_one(self, run: RunSpec) -> RunResult:
        command = main_command(run, str(self.log_root), self.python)
        start = time.perf_counter()
        with self._lock:  # no new process once stop() has begun
            if self._stopping:
                return RunResult(run, "interrupted")
            try:
                process = subprocess.Popen(command, stdout=subprocess.PIPE,
                                           stderr=subprocess.PIPE, text=True)
            except OSError as error:  # e.g. the interpreter is gone: this run fails, not all
                return RunResult(run, "failed", message=f"cannot start main.py: {error}")
            self._processes.add(process)
        _, stderr = process.communicate()
        wall = time.perf_counter() - start
        with self._lock:
            self._processes.discard(process)
            if self._stopping:
                return RunResult(run, "interrupted", wall)
        if process.returncode != 0:
            return RunResult(run, "failed", wall, f"exit status {process.returncode}\n"
                             + tail(stderr))
        state, why = run_state(run, self.log_root)
        if state != "done":
            return RunResult(run, "failed", wall, f"main.py exited 0 but its run is {state} "
                             f"({why or 'no folder'}) in {self.log_root / run.name}\n"
                             + tail(stderr))
        marker = {"command": command[1:], "wall_seconds": round(wall, 2)}
        try:  # only a record of the wall time: config.json says the run is complete
            (self.log_root / run.name / MARKER).write_text(json.dumps(marker, indent=2) + "\n")
        except OSError:
            pass
        return RunResult(run, "done", wall, metrics=load_metrics(self.log_root / run.name))

    def stop(self) -> None:
        """Stop every running process; their runs count as interrupted and rerun next time."""
        with self._lock:
            self._stopping = True
            processes = list(self._processes)
        for process in processes:
            process.terminate()

    def run_all(self, runs: Sequence[RunSpec]) -> list[RunResult]:
        """Run ``runs``, longest first so the pool finishes sooner; print a line per run."""
        results: list[RunResult] = []
        ordered = sorted(runs, key=RunSpec.estimated_cost, reverse=True)
        with ThreadPoolExecutor(max_workers=self.workers) as pool:
            futures = [pool.submit(self.run_one, run) for run in ordered]
            try:
                for future in as_completed(futures):
                    result = future.result()
                    results.append(result)
                    print(f"[{len(results)}/{len(runs)}] {progress_line(result)}", flush=True)
            except KeyboardInterrupt:
                # Leaving the with-block waits for the running processes, which stop() ends.
                self.stop()
                for future in futures:
                    future.cancel()
                raise
        return results


def tail(text: str, lines: int = 15) -> str:
    """The last ``lines`` lines of a process's output, indented for the report."""
    kept = text.strip().splitlines()[-lines:]
    return "\n".join(f"    {line}" for line in kept) if kept else "    (no output on stderr)"


def load_metrics(run_dir: Path) -> RunMetrics | None:
    """The run's ``RunMetrics``, or None if it logged no epoch."""
    try:
        return metrics_of_folder(run_dir)
    except ValueError:
        return None


def load_wall_seconds(run_dir: Path) -> float | None:
    try:
        return float(json.loads((run_dir / MARKER).read_text())["wall_seconds"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def progress_line(result: RunResult) -> str:
    if result.status == "failed":
        return f"FAILED {result.run.name} ({result.message.splitlines()[0]})"
    if result.status == "interrupted":
        return f"interrupted {result.run.name}"
    metrics = result.metrics
    scores = (f"success {metrics.success:.2f}, total reward {metrics.reward:.1f} "
              f"(last {LAST_EPOCHS} epochs)" if metrics else "no epochs logged")
    return f"done {result.run.name} in {result.wall_seconds:.1f} s: {scores}"


# ---------------------------------------------------------------------------------------------
# The summary table.

def mean_std(values: Sequence[float], digits: int) -> str:
    """``mean ± std`` over seeds (population std); the mean alone for one seed."""
    mean = sum(values) / len(values)
    if len(values) == 1:
        return f"{mean:.{digits}f}"
    std = (sum((v - mean) ** 2 for v in values) / len(values)) ** 0.5
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def summary_table(results: Sequence[RunResult]) -> str:
    """A Markdown table, one row per run setting (seeds together), in handout order."""
    rows = [f"| run | problems | seeds | {HEADINGS['success']} | {HEADINGS['reward']} "
            f"| {HEADINGS['first_090']} | wall s per seed |", "|---|---|---|---|---|---|---|"]
    settings: dict[RunSpec, list[RunResult]] = {}
    for result in sorted(results, key=lambda r: r.run.seed):
        settings.setdefault(result.run.setting, []).append(result)
    order = [run.setting for run in select_runs(["all"])]
    for setting in sorted(settings, key=lambda s: order.index(s) if s in order else len(order)):
        group = settings[setting]
        finished = [r for r in group if r.status in ("done", "skipped") and r.metrics]
        metrics = [r.metrics for r in finished]
        not_finished = [f"{r.run.seed} {r.status}" for r in group if r not in finished]
        if metrics:
            success = mean_std([m.success for m in metrics], 3)
            reward = mean_std([m.reward for m in metrics], 1)
            first = ", ".join("never" if m.first_090 is None else str(m.first_090)
                              for m in metrics)
        else:
            success = reward = first = "—"
        walls = [r.wall_seconds for r in finished if r.wall_seconds is not None]
        wall = mean_std(walls, 0) if walls else "—"
        seeds = str(len(finished)) + (f" ({', '.join(not_finished)})" if not_finished else "")
        rows.append(f"| {setting.describe()} | {', '.join(problems_of(setting)) or '—'} "
                    f"| {seeds} | {success} | {reward} | {first} | {wall} |")
    return "\n".join(rows)


# ---------------------------------------------------------------------------------------------
# The command line.

def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(
        prog="experiments.py",
        description="Run the handout's experiments (main.py runs) by problem name.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("names", nargs="+", choices=NAMES, metavar="NAME",
                        help=f"problems to run: {', '.join(NAMES)}")
    parser.add_argument("--seeds", type=integer_at_least(1), default=1,
                        help=f"seeds per run: {FIRST_SEED}, {FIRST_SEED + 1}, ...")
    parser.add_argument("--workers", type=integer_at_least(1), default=os.cpu_count() or 1,
                        help="main.py processes running at once")
    parser.add_argument("--log_root", default=DEFAULT_LOG_ROOT,
                        help="folder the run folders go into")
    parser.add_argument("--dry_run", action="store_true",
                        help="print the main.py commands, one per line, and run nothing")
    parser.add_argument("--status", action="store_true",
                        help="print each run's state (done, stale, crashed, unfinished, missing) "
                             "and run nothing")
    parser.add_argument("--force", action="store_true",
                        help="rerun every run, also those done with the current code")
    parser.add_argument("--check", action="store_true",
                        help="after the runs, check them against what correct solutions reach "
                             "(check_results.py)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    runs = select_runs(args.names, args.seeds)
    log_root = Path(args.log_root)
    if args.dry_run:
        for run in runs:
            print(shlex.join(main_command(run, str(log_root))))
        return 0
    if args.status:
        print(status_table(runs, log_root))
        return 0

    skipped, to_run, results = plan_runs(runs, log_root, args.force)
    print(f"{len(runs)} runs: {len(skipped)} finished earlier, {len(to_run)} to run on "
          f"{min(args.workers, max(len(to_run), 1))} workers; logs in {log_root}", flush=True)

    start = time.perf_counter()
    runner = Runner(log_root, args.workers)
    try:
        results += runner.run_all(to_run)
    except KeyboardInterrupt:
        print("\ninterrupted: run the same command again to finish the remaining runs",
              file=sys.stderr)
        return 130
    wall = time.perf_counter() - start

    results += skipped
    failed = [r for r in results if r.status == "failed"]
    for result in failed:
        print(f"\nFAILED {result.run.name}: {result.message}", file=sys.stderr)
    print(f"\n{summary_table(results)}\n")
    print(f"{len(to_run)} runs in {wall:.0f} s wall with {args.workers} workers "
          f"({len(skipped)} skipped, {len(failed)} failed). "
          f"Figures: python plot_results.py --log_root {shlex.quote(str(log_root))}")
    if args.check:
        print(flush=True)
        # Its own process: check_results.py imports this module for the handout's run list.
        checked = subprocess.run([sys.executable, str(REPO / "check_results.py"),
                                  str(log_root)]).returncode
        return 1 if failed or checked != 0 else 0
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

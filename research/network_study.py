"""Past the network's wall: which Q-network learns bit flipping at 100 bits and beyond, and how
far a network trained on a few bits reaches without further training.

    python -m research.network_study dqn --num_bits 100 --q_network bitwise --hidden_dim 64
    python -m research.network_study fit --num_bits 100 --q_network bitwise_no_summary
    python -m research.network_study zero_shot --train_bits 5 10 20
    python -m research.network_study table          # every result so far, as one table
    python -m research.network_study figure         # both figures again, from the results
    python -m research.network_study timings        # the done-when measurements (idle machine)
    python -m research.network_study scaling        # success against n up to 1,000 bits
    python -m research.network_study compare RUN_A RUN_B   # identical logged scalars?

``dqn`` runs ``main.py`` (HER future unless ``--her_type`` says otherwise) as its own process and
``fit`` runs ``fit_optimal_q``; both record, in ``research/results/network_study.jsonl``, the
steps and the wall time until the success rate first reaches 0.9: for ``dqn`` the 50-epoch mean
of the logged success rate, from the start of ``main.py``; for ``fit`` the greedy success rate
at every evaluated goal distance. A cell already in the file is not run again (``--redo`` runs
it anyway), so a study that is stopped resumes where it was; ``table`` adds up the wall time of
every cell. ``zero_shot`` trains at each ``--train_bits`` and evaluates the saved network,
greedy, at every ``--eval_bits``, with goals at the random distance training uses and at fixed
distances.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from command_line import OneLineErrorParser, integer_at_least
from config import HER_TYPES
from run_metrics import LEVEL, WINDOW, first_epoch_running_mean_reaches, scalar_series

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "research" / "results" / "network_study.jsonl"
FIGURE = REPO / "research" / "figures" / "zero_shot"
SCALING_FIGURE = REPO / "research" / "figures" / "scaling_networks"
THRESHOLD = LEVEL
# main.py, with every network of research.q_networks as a choice of --q_network.
RUN_MAIN = "import sys; from research.network_study import main_py; sys.exit(main_py())"


def main_py() -> int:
    """``main.py`` with the research networks too, for ``RUN_MAIN``: its flags are parsed with
    ``--q_network`` set aside, so any key of ``research.q_networks.Q_NETWORKS`` passes, and the
    table of networks that the trainer builds from is widened with them."""
    import dataclasses
    import signal

    import config
    import main
    import q_network
    from research import q_networks

    argv = sys.argv[1:]
    if "--q_network" in argv:
        at = argv.index("--q_network")
        run_config = dataclasses.replace(config.parse_config(argv[:at] + argv[at + 2:]),
                                         q_network=argv[at + 1])
    else:
        run_config = config.parse_config(argv)
    q_network.Q_NETWORKS.update(q_networks.VARIANTS)
    signal.signal(signal.SIGTERM, main.stop_like_ctrl_c)
    return main.run(run_config)


def load_average() -> float:
    """The machine's 1-minute load average (what else was running), or -1 where unknown."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return -1.0


def best_window_mean(success: Sequence[float], window: int = WINDOW) -> float:
    """The highest mean success rate over ``window`` consecutive epochs (over all of them if
    there are fewer)."""
    window = min(window, len(success))
    return max(sum(success[i:i + window]) / window for i in range(len(success) - window + 1))


def read_results(path: Path = RESULTS) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def append_result(row: dict[str, Any], path: Path = RESULTS) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as file:
        file.write(json.dumps(row) + "\n")


def find_result(key: dict[str, Any], path: Path = RESULTS) -> dict[str, Any] | None:
    """The newest result with these values (a cell run again with --redo replaces the old one)."""
    for row in reversed(read_results(path)):
        if all(row.get(name) == value for name, value in key.items()):
            return row
    return None


def dqn_cell(num_bits: int, q_network: str, hidden_dim: int, her_type: str, seed: int,
             num_epochs: int, extra_flags: Sequence[str] = (), log_dir: Path | None = None
             ) -> dict[str, Any]:
    """Train with ``main.py`` (``RUN_MAIN``) in its own process; the epoch and the wall time
    (from the start of the process) at which the 50-epoch mean success rate first reaches
    0.9."""
    from research.q_networks import load_checkpoint

    with tempfile.TemporaryDirectory() as scratch:
        log_dir = Path(scratch) if log_dir is None else log_dir
        run_name = f"{num_bits}bits_{q_network}_h{hidden_dim}_{her_type}_seed{seed}"
        command = [sys.executable, "-c", RUN_MAIN, "--num_bits", str(num_bits), "--num_epochs",
                   str(num_epochs), "--her_type", her_type, "--q_network", q_network,
                   "--hidden_dim", str(hidden_dim), "--seed", str(seed), "--log_dir",
                   str(log_dir), "--run_name", run_name, *extra_flags]
        load_before = load_average()
        start = time.perf_counter()
        result = subprocess.run(command, cwd=REPO, capture_output=True, text=True)
        wall = time.perf_counter() - start
        if result.returncode != 0:
            raise RuntimeError(f"{' '.join(command)} failed: {result.stderr.strip()}")
        q_net, checkpoint = load_checkpoint(log_dir / run_name)
        pairs = pair_values(q_net) if q_network == "bitwise_no_summary" else None
    history = checkpoint["history"]
    success = [epoch["success_rate"] for epoch in history]
    seconds = [epoch["seconds"] for epoch in history]
    startup = wall - sum(seconds)  # imports, set-up and the final save
    reached = first_epoch_running_mean_reaches(success, THRESHOLD, WINDOW)
    return {
        "study": "dqn", "num_bits": num_bits, "q_network": q_network, "hidden_dim": hidden_dim,
        "her_type": her_type, "seed": seed, "num_epochs": num_epochs,
        "extra_flags": list(extra_flags),
        "epochs_to_090": None if reached is None else reached + 1,
        "seconds_to_090": None if reached is None else startup + sum(seconds[:reached + 1]),
        "wall_s": wall, "final_success": sum(success[-WINDOW:]) / len(success[-WINDOW:]),
        "best_window_success": best_window_mean(success),
        "load_average": [load_before, load_average()], "host": platform.node(),
        "success_by_epoch": [round(rate, 4) for rate in success],
        **({} if pairs is None else {"pair_values": pairs}),
    }


def pair_values(q_net: Any) -> dict[str, float]:
    """The four Q-values of a ``bitwise_no_summary`` network, one per ``(state_i, goal_i)``
    pair ("01" is a 0 bit whose goal is 1). With no summary they do not depend on the other bits,
    so they are the whole greedy policy: it reaches every goal exactly when both differing pairs
    ("01", "10") score above both matching ones ("00", "11")."""
    import torch

    state_and_goal = torch.tensor([[0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0, 1.0]])
    with torch.no_grad():
        values = q_net(state_and_goal)[0].tolist()
    pairs = ("00", "01", "10", "11")
    return {pair: round(value, 4) for pair, value in zip(pairs, values, strict=True)}


def ranks_every_differing_bit_first(pairs: dict[str, float]) -> bool:
    """Whether the greedy policy of these pair values flips only differing bits."""
    return min(pairs["01"], pairs["10"]) > max(pairs["00"], pairs["11"])


def fit_cell(num_bits: int, q_network: str, hidden_dim: int, steps: int, eval_every: int,
             distances: Sequence[int], episodes: int, seed: int = 0) -> dict[str, Any]:
    """Regress on the optimal Q-values; the first evaluation whose greedy success rate is at
    least 0.9 at every distance of ``distances``."""
    from research.fit_optimal_q import fit_optimal_q

    load_before = load_average()
    rows = []
    reached = None
    for row in fit_optimal_q(num_bits, steps=steps, eval_every=eval_every, distances=distances,
                             hidden_dim=hidden_dim, episodes=episodes, seed=seed,
                             q_network=q_network):
        rows.append({"step": row.step, "loss": row.loss, "seconds": row.seconds,
                     "success": {str(d): rate for d, rate in row.success_rates.items()}})
        print(f"  step {row.step}: loss {row.loss:.3f}, success {row.success_rates}, "
              f"{row.seconds:.0f} s", flush=True)
        if min(row.success_rates.values()) >= THRESHOLD:
            reached = row
            break  # the question is when it gets there, not what it does after
    return {
        "study": "fit", "num_bits": num_bits, "q_network": q_network, "hidden_dim": hidden_dim,
        "seed": seed, "steps": steps, "distances": list(distances),
        "steps_to_090": None if reached is None else reached.step,
        "seconds_to_090": None if reached is None else reached.seconds,
        "wall_s": rows[-1]["seconds"], "last": rows[-1],
        "load_average": [load_before, load_average()], "host": platform.node(),
    }


def random_goal_distances(num_bits: int, num_episodes: int, generator) -> Any:
    """Start-goal distances of ``BitFlipEnv.reset()``'s goals: a uniform state and a uniform
    goal differ in Binomial(n, 1/2) bits, drawn again where that is 0 (the env never starts
    at its goal)."""
    import torch

    distances = torch.zeros(num_episodes, dtype=torch.int64)
    while (distances == 0).any():
        redraw = distances == 0
        bits = torch.randint(0, 2, (int(redraw.sum()), num_bits), generator=generator)
        distances[redraw] = bits.sum(dim=1)
    return distances


def zero_shot_rates(q_net, num_bits: int, fixed_distances: Sequence[int], episodes: int,
                    seed: int = 0) -> dict[str, float]:
    """Greedy success of ``q_net`` at ``num_bits`` bits: ``"random"`` with the env's goals, and
    one entry per fixed distance (those at most ``num_bits``)."""
    import torch

    from research.fit_optimal_q import greedy_success_rate_at

    generator = torch.Generator().manual_seed(seed)
    rates = {"random": greedy_success_rate_at(
        q_net, num_bits, random_goal_distances(num_bits, episodes, generator), generator)}
    for distance in fixed_distances:
        if distance <= num_bits:
            rates[str(distance)] = greedy_success_rate_at(
                q_net, num_bits, torch.full((episodes,), distance), generator)
    return rates


def zero_shot(train_bits: Sequence[int], eval_bits: Sequence[int], num_epochs: int,
              hidden_dim: int, q_network: str, seed: int, episodes: int,
              fixed_distances: Sequence[int], redo: bool) -> None:
    import torch

    from research.q_networks import load_checkpoint

    torch.set_num_threads(1)
    runs = REPO / "research" / "results" / "zero_shot_runs"
    for trained_at in train_bits:
        run_dir = runs / f"{trained_at}bits_{q_network}_h{hidden_dim}_seed{seed}"
        training = find_result({"study": "dqn", "num_bits": trained_at, "q_network": q_network,
                                "hidden_dim": hidden_dim, "seed": seed,
                                "num_epochs": num_epochs, "her_type": "future"})
        if training is None or redo or not (run_dir / "q_network.pt").is_file():
            run_dir.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory() as scratch:
                training = dqn_cell(trained_at, q_network, hidden_dim, "future", seed,
                                    num_epochs, log_dir=Path(scratch))
                run_dir.mkdir(exist_ok=True)
                name = f"{trained_at}bits_{q_network}_h{hidden_dim}_future_seed{seed}"
                (run_dir / "q_network.pt").write_bytes(
                    (Path(scratch) / name / "q_network.pt").read_bytes())
            append_result(training)
        print(f"trained at {trained_at} bits: {num_epochs} epochs, {training['wall_s']:.0f} s, "
              f"last-50 success {training['final_success']:.2f}", flush=True)
        q_net, _ = load_checkpoint(run_dir)
        for num_bits in eval_bits:
            key = {"study": "zero_shot", "train_bits": trained_at, "num_bits": num_bits,
                   "q_network": q_network, "hidden_dim": hidden_dim, "seed": seed,
                   "num_epochs": num_epochs, "episodes": episodes}
            if find_result(key) is not None and not redo:
                continue
            start = time.perf_counter()
            rates = zero_shot_rates(q_net, num_bits, fixed_distances, episodes)
            row = key | {"success": rates, "wall_s": time.perf_counter() - start,
                         "load_average": load_average()}
            append_result(row)
            print(f"  at {num_bits} bits: {rates} ({row['wall_s']:.0f} s)", flush=True)


def plot_zero_shot(rows: Sequence[dict[str, Any]]):
    """Success against the number of bits, one panel per network and one line per training
    size: solid with the env's random goals, dotted with goals 1 bit away."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    networks = sorted({row["q_network"] for row in rows})
    figure, axes = plt.subplots(1, len(networks), figsize=(5.2 * len(networks), 4.0),
                                squeeze=False, sharey=True)
    for axis, network in zip(axes[0], networks, strict=True):
        for trained_at in sorted({row["train_bits"] for row in rows
                                  if row["q_network"] == network}):
            mine = sorted((row for row in rows if row["train_bits"] == trained_at
                           and row["q_network"] == network), key=lambda row: row["num_bits"])
            line, = axis.plot([row["num_bits"] for row in mine],
                              [row["success"]["random"] for row in mine], marker="o",
                              label=f"trained at {trained_at} bits, random goals",
                              gid=f"{network}_{trained_at}_random")
            near = [(row["num_bits"], row["success"]["1"]) for row in mine
                    if "1" in row["success"]]
            axis.plot(*zip(*near, strict=True), linestyle=":", marker="x",
                      color=line.get_color(), label=f"trained at {trained_at} bits, goals 1 bit "
                      "away", gid=f"{network}_{trained_at}_1")
        axis.set_xscale("log")
        axis.set_ylim(-0.03, 1.03)
        axis.set_xlabel("bits at evaluation (no training there)")
        axis.set_title(f"--q_network {network}", fontsize=10)
        axis.legend(fontsize=7, loc="lower left")
    axes[0][0].set_ylabel("greedy success rate")
    figure.suptitle("Zero-shot: trained with HER future at 5, 10 or 20 bits for 200 epochs")
    figure.tight_layout()
    return figure


def table(rows: Sequence[dict[str, Any]]) -> str:
    """Every dqn and fit result as one markdown table, and their total wall time."""
    lines = ["| study | bits | network | hidden | HER | seed | budget | to 0.9: steps | "
             "to 0.9: wall s | best 50-epoch mean / last fit eval | last 50 epochs | load |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    total = 0.0
    for row in rows:
        total += row["wall_s"]
        if row["study"] == "dqn":
            steps = "never" if row["epochs_to_090"] is None else \
                f"{row['epochs_to_090']} epochs ({40 * row['epochs_to_090']:,} grad steps)"
            budget = " ".join([f"{row['num_epochs']} epochs", *row.get("extra_flags", [])])
            her, reached = row["her_type"], f"{row['best_window_success']:.2f}"
            last = f"{row['final_success']:.2f}"
        elif row["study"] == "fit":
            steps = "never" if row["steps_to_090"] is None else f"{row['steps_to_090']:,}"
            budget, her = f"{row['steps']:,} steps", "(fit)"
            reached = " / ".join(f"{d}: {r:.2f}" for d, r in row["last"]["success"].items())
            last = ""
        else:
            continue
        seconds = "" if row["seconds_to_090"] is None else f"{row['seconds_to_090']:.0f}"
        load = "/".join(f"{x:.1f}" for x in row["load_average"])
        lines.append(f"| {row['study']} | {row['num_bits']} | {row['q_network']} | "
                     f"{row['hidden_dim']} | {her} | {row['seed']} | {budget} | {steps} | "
                     f"{seconds} | {reached} | {last} | {load} |")
    return "\n".join(lines) + f"\n\n{len(lines) - 2} runs, {total:.0f} s of wall time in all."


# The extended scaling study: for each n, each network and each HER type, one main.py run of a
# fixed budget of epochs. The budgets give the assignment's mlp what the earlier study showed it
# needs below 100 bits (50 bits reached 0.9 after 1,243 epochs) and far less above, where no run
# of it has had a single success; a bitwise network learns within 100 epochs wherever it learns.
SCALING_BITS = (10, 20, 50, 100, 1000)
SCALING_NETWORKS = {"mlp": 256, "bitwise_no_summary": 64}  # network -> hidden units
SCALING_HER = ("no_hindsight", "final", "future")
SCALING_BUDGET = {  # (bits, network) -> epochs
    (10, "mlp"): 300, (20, "mlp"): 600, (50, "mlp"): 1500, (100, "mlp"): 300, (1000, "mlp"): 20,
    (10, "bitwise_no_summary"): 100, (20, "bitwise_no_summary"): 100,
    (50, "bitwise_no_summary"): 100, (100, "bitwise_no_summary"): 100,
    (1000, "bitwise_no_summary"): 70,  # these three HER future cells are also `timings` runs
}
# An epoch at 1,000 bits stores about 160 MB of transitions: the buffer is capped there.
SCALING_EXTRA = {1000: ["--buffer_size", "300000"]}


def scaling_cells(bits: Sequence[int], networks: Sequence[str],
                  her_types: Sequence[str]) -> list[dict[str, Any]]:
    """The study's cells as ``dqn_cell`` keys, the cheapest first, so a stopped study has the
    most cells done."""
    cells = [{"study": "dqn", "num_bits": n, "q_network": network,
              "hidden_dim": SCALING_NETWORKS[network], "her_type": her, "seed": 42,
              "num_epochs": SCALING_BUDGET[n, network], "extra_flags": SCALING_EXTRA.get(n, [])}
             for n in bits for network in networks for her in her_types]
    return sorted(cells, key=lambda cell: cell["num_bits"] * cell["num_epochs"])


# 1,000 bits learned and held with HER future: a lower discount, advantage learning and a little
# exploration (see research/README.md, "1,000 bits held" and "... and a little exploration").
# Run with ``dqn --num_bits 1000 --q_network bitwise_no_summary --her_type future --num_epochs
# 300 --seeds 42 43 44 --extra`` and these flags.
HELD_FLAGS = ["--buffer_size", "300000", "--gamma", "0.9", "--advantage_learning", "0.99",
              "--epsilon", "0.01"]
HELD_CELLS = [{"study": "dqn", "num_bits": 1000, "q_network": "bitwise_no_summary",
               "hidden_dim": 64, "her_type": "future", "seed": seed, "num_epochs": 300,
               "extra_flags": HELD_FLAGS} for seed in (42, 43, 44)]


def recorded_held_rows(path: Path = RESULTS) -> list[dict[str, Any]]:
    """The recorded rows of ``HELD_CELLS``: the 1,000-bit runs that learned and held."""
    return [row for row in (find_result(cell, path) for cell in HELD_CELLS) if row is not None]


def held_over_last_epochs(success: Sequence[float], last: int = 100,
                          window: int = WINDOW) -> float:
    """The lowest ``window``-epoch mean success rate over the windows that end in the last
    ``last`` epochs: what the run held."""
    return min(sum(success[end - window + 1:end + 1]) / window
               for end in range(len(success) - last, len(success)))


def recorded_scaling_rows(path: Path = RESULTS) -> list[dict[str, Any]]:
    """The recorded result of every cell of the whole study, whichever cells a command ran: the
    figure always shows them all."""
    cells = scaling_cells(SCALING_BITS, list(SCALING_NETWORKS), SCALING_HER)
    return [row for row in (find_result(cell, path) for cell in cells) if row is not None]


def scaling_table(rows: Sequence[dict[str, Any]]) -> str:
    """One row per n and network: for each HER type the success over the last 50 epochs and the
    epoch (and seconds) at which the 50-epoch mean first reached 0.9."""
    header = "| bits | network | budget | " + " | ".join(
        f"{her}: last 50 / to 0.9" for her in SCALING_HER) + " |"
    lines = [header, "|---|---|---|" + "---|" * len(SCALING_HER)]
    by_key = {(r["num_bits"], r["q_network"], r["her_type"]): r for r in rows}
    for n in SCALING_BITS:
        for network in SCALING_NETWORKS:
            cells = [by_key.get((n, network, her)) for her in SCALING_HER]
            if not any(cells):
                continue
            text = []
            for cell in cells:
                if cell is None:
                    text.append("not run")
                    continue
                reached = "never" if cell["epochs_to_090"] is None else \
                    f"epoch {cell['epochs_to_090']}, {cell['seconds_to_090']:.0f} s"
                text.append(f"{cell['final_success']:.2f} / {reached}")
            budget = f"{SCALING_BUDGET[n, network]} epochs"
            lines.append(f"| {n} | {network} | {budget} | " + " | ".join(text) + " |")
    return "\n".join(lines)


def plot_scaling(rows: Sequence[dict[str, Any]], held: Sequence[dict[str, Any]] = ()):
    """Success over the last 50 epochs against n, one line per network and HER type; ``held``
    (rows of ``HELD_CELLS``) adds the 1,000-bit runs with their flags, the lowest 50-epoch mean
    of their last 100 epochs over the seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6.4, 6.4))
    styles = {"mlp": "--", "bitwise_no_summary": "-"}
    colors = {"no_hindsight": "tab:gray", "final": "tab:blue", "future": "tab:green"}
    for network in SCALING_NETWORKS:
        for her in SCALING_HER:
            mine = sorted((r for r in rows if r["q_network"] == network and r["her_type"] == her),
                          key=lambda r: r["num_bits"])
            if mine:
                axis.plot([r["num_bits"] for r in mine], [r["final_success"] for r in mine],
                          linestyle=styles[network], marker="o", color=colors[her],
                          label=f"{network}, {her}", gid=f"{network}_{her}")
    if held:
        lowest = min(held_over_last_epochs(row["success_by_epoch"]) for row in held)
        axis.plot([1000], [lowest], linestyle="none", marker="*", markersize=12,
                  color=colors["future"], gid="held",
                  label=f"bitwise_no_summary, future,\n{' '.join(HELD_FLAGS[2:])}:\n"
                        f"lowest 50-epoch mean of the last 100 epochs,\n"
                        f"worst of {len(held)} seeds")
    axis.set_xscale("log")
    axis.set_ylim(-0.03, 1.03)
    axis.set_xlabel("bits (n)")
    axis.set_ylabel("success rate, last 50 epochs")
    axis.set_title("DQN on bit flipping: the assignment's mlp and a bitwise network", fontsize=10)
    # Below the axes, so that no entry hides a point.
    axis.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)
    figure.tight_layout()
    return figure


# The done-when measurements, (bits, seed, epochs, more main.py flags); run `timings` on an idle
# machine. At 1,000 bits an epoch stores about 160 MB of transitions: the buffer is capped.
TIMINGS = [(100, 42, 100, []), (100, 43, 100, []), (100, 44, 100, []), (50, 42, 100, []),
           (1000, 42, 70, ["--buffer_size", "300000"])]


def compare_scalars(run_a: Path, run_b: Path) -> list[str]:
    """The scalar tags whose logged (epoch, value) series differ between two runs, wall-clock
    timings left out; each tag's values are compared exactly, and how many of them there are."""
    a, b = scalar_series(run_a), scalar_series(run_b)
    differing = sorted(set(a) ^ set(b))
    for tag in sorted(set(a) & set(b)):
        if tag != "timing/epoch_seconds" and a[tag] != b[tag]:
            differing.append(tag)
    for tag in sorted(set(a) & set(b)):
        if tag != "timing/epoch_seconds":
            print(f"{tag}: {len(a[tag])} values, {'same' if a[tag] == b[tag] else 'DIFFERENT'}")
    return differing


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(prog="python -m research.network_study",
                                description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    for name in ("dqn", "fit", "zero_shot"):
        sub = commands.add_parser(name)
        sub.error = parser.error  # one-line errors for the subcommands too
        sub.add_argument("--q_network", default="bitwise",
                         help="a key of research.q_networks.Q_NETWORKS")
        sub.add_argument("--hidden_dim", type=integer_at_least(1), default=64)
        sub.add_argument("--redo", action="store_true", help="run a cell already recorded")
        if name in ("dqn", "fit"):
            sub.add_argument("--num_bits", type=integer_at_least(2), default=100)
        if name == "dqn":
            sub.add_argument("--her_type", choices=HER_TYPES, default="future")
            sub.add_argument("--seeds", type=int, nargs="+", default=[42])
            sub.add_argument("--num_epochs", type=integer_at_least(1), default=300)
            sub.add_argument("--extra", nargs=argparse.REMAINDER, default=[],
                             help="more main.py flags (last)")
        if name == "fit":
            sub.add_argument("--steps", type=integer_at_least(1), default=10_000)
            sub.add_argument("--eval_every", type=integer_at_least(1), default=500)
            sub.add_argument("--episodes", type=integer_at_least(1), default=100)
        if name == "zero_shot":
            sub.add_argument("--train_bits", type=integer_at_least(2), nargs="+",
                             default=[5, 10, 20])
            sub.add_argument("--eval_bits", type=integer_at_least(2), nargs="+",
                             default=[5, 10, 20, 50, 100, 200, 500, 1000])
            sub.add_argument("--num_epochs", type=integer_at_least(1), default=200)
            sub.add_argument("--seed", type=int, default=42)
            sub.add_argument("--episodes", type=integer_at_least(1), default=100)
            sub.add_argument("--distances", type=integer_at_least(1), nargs="+",
                             default=[1, 10, 100, 1000])
    compare = commands.add_parser("compare", help="are two runs' logged scalars identical?")
    compare.error = parser.error
    compare.add_argument("run_a", type=Path)
    compare.add_argument("run_b", type=Path)
    commands.add_parser("table")
    commands.add_parser("figure")
    scaling = commands.add_parser("scaling", help="success against n up to 1,000 bits")
    scaling.error = parser.error
    scaling.add_argument("--bits", type=integer_at_least(2), nargs="+", default=SCALING_BITS,
                         choices=SCALING_BITS, metavar="N")
    scaling.add_argument("--networks", nargs="+", default=list(SCALING_NETWORKS),
                         choices=list(SCALING_NETWORKS))
    scaling.add_argument("--her_types", nargs="+", default=list(SCALING_HER),
                         choices=SCALING_HER)
    scaling.add_argument("--dry_run", action="store_true",
                         help="list the cells still to run, run nothing")
    timings = commands.add_parser("timings")
    timings.add_argument("--q_network", default="bitwise_no_summary")
    timings.add_argument("--hidden_dim", type=integer_at_least(1), default=64)
    timings.add_argument("--record", action="store_true",
                         help="also append each run to the results file")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "q_network", None) is not None:
        from research.q_networks import Q_NETWORKS

        if args.q_network not in Q_NETWORKS:
            parser.error(f"argument --q_network: unknown {args.q_network!r}; choose from "
                         f"{', '.join(Q_NETWORKS)}")
    if args.command == "dqn":
        for seed in args.seeds:
            key = {"study": "dqn", "num_bits": args.num_bits, "q_network": args.q_network,
                   "hidden_dim": args.hidden_dim, "her_type": args.her_type, "seed": seed,
                   "num_epochs": args.num_epochs, "extra_flags": args.extra}
            row = None if args.redo else find_result(key)
            if row is None:
                row = dqn_cell(args.num_bits, args.q_network, args.hidden_dim, args.her_type,
                               seed, args.num_epochs, args.extra)
                append_result(row)
            print(json.dumps(row), flush=True)
    elif args.command == "fit":
        from research.success_by_distance import default_distances

        distances = default_distances(args.num_bits)
        key = {"study": "fit", "num_bits": args.num_bits, "q_network": args.q_network,
               "hidden_dim": args.hidden_dim, "steps": args.steps}
        row = None if args.redo else find_result(key)
        if row is None:
            row = fit_cell(args.num_bits, args.q_network, args.hidden_dim, args.steps,
                           args.eval_every, distances, args.episodes)
            append_result(row)
        print(json.dumps(row), flush=True)
    elif args.command == "zero_shot":
        zero_shot(args.train_bits, args.eval_bits, args.num_epochs, args.hidden_dim,
                  args.q_network, args.seed, args.episodes, args.distances, args.redo)
    elif args.command == "compare":
        for run in (args.run_a, args.run_b):
            if not list(run.glob("events.out.tfevents.*")):
                parser.error(f"no TensorBoard events in {run}")
        differing = compare_scalars(args.run_a, args.run_b)
        print("identical" if not differing else f"differ: {', '.join(differing)}")
        return 0 if not differing else 1
    elif args.command == "table":
        print(table(read_results()))
    elif args.command == "figure":
        rows = [row for row in read_results() if row["study"] == "zero_shot"]
        scaling_rows = recorded_scaling_rows()
        if not rows and not scaling_rows:
            parser.error(f"no zero_shot or scaling results in {RESULTS}; run them first")
        scaling_figure = scaling_rows and plot_scaling(scaling_rows, recorded_held_rows())
        for path, figure in ((FIGURE, rows and plot_zero_shot(rows)),
                             (SCALING_FIGURE, scaling_figure)):
            if figure:
                for suffix in (".png", ".pdf"):
                    figure.savefig(path.with_suffix(suffix), dpi=120)
                print(f"wrote {path}.png and .pdf")
    elif args.command == "scaling":
        start = time.perf_counter()
        cells = scaling_cells(args.bits, args.networks, args.her_types)
        todo = [cell for cell in cells if find_result(cell) is None]
        print(f"{len(cells) - len(todo)} of {len(cells)} cells done; {len(todo)} to run",
              flush=True)
        for cell in todo:
            print(f"{cell['num_bits']} bits, {cell['q_network']}, {cell['her_type']}, "
                  f"{cell['num_epochs']} epochs", flush=True)
            if args.dry_run:
                continue
            row = dqn_cell(cell["num_bits"], cell["q_network"], cell["hidden_dim"],
                           cell["her_type"], cell["seed"], cell["num_epochs"],
                           cell["extra_flags"])
            append_result(row)
        rows = [row for row in (find_result(cell) for cell in cells) if row is not None]
        print(scaling_table(rows))
        if rows and not args.dry_run:
            figure = plot_scaling(recorded_scaling_rows(), recorded_held_rows())
            for suffix in (".png", ".pdf"):
                figure.savefig(SCALING_FIGURE.with_suffix(suffix), dpi=120)
            total = sum(row["wall_s"] for row in rows)
            print(f"this command: {time.perf_counter() - start:.0f} s; the {len(rows)} cells "
                  f"took {total:.0f} s of wall time in all; wrote {SCALING_FIGURE}.png and .pdf")
    elif args.command == "timings":
        print(f"load average before: {load_average():.2f} (run this on an idle machine)")
        for num_bits, seed, num_epochs, extra in TIMINGS:
            row = dqn_cell(num_bits, args.q_network, args.hidden_dim, "future", seed,
                           num_epochs, extra)
            if args.record:
                append_result(row)
            seconds = row["seconds_to_090"]
            print(f"{num_bits} bits, seed {seed}: 50-epoch mean >= 0.9 after "
                  f"{row['epochs_to_090']} epochs, "
                  f"{'never' if seconds is None else f'{seconds:.1f} s'} from the start of "
                  f"main.py; load average {row['load_average']}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The action gap of trained bit-flip networks against the distance to the goal.

    python -m research.action_gap RUN [RUN ...] [--labels A B ...] [--figure PATH]

With a state and a goal k bits apart, the greedy policy moves towards the goal exactly when the
lowest Q-value of a bit that differs is above the highest Q-value of a bit that matches. That
margin (negative: the greedy action flips a matching bit, away from the goal) is the action gap
that decides each step. For each distance k this script draws ``--samples`` random
(state, goal) pairs k bits apart, evaluates each run's saved ``q_network.pt``, and prints the
mean and the smallest margin.

Beside them it prints the margin of the values that the trainer's updates converge to if a
network could represent them exactly: the fixed point of its Bellman operator on the distance
to the goal (reward 0 on reaching the goal, -1 otherwise, discount gamma, and, as the replay
buffer stores no done flag, bootstrapping after the goal too). That margin shrinks about as
gamma ** k: at gamma 0.98 and k = 500 it is below 1e-4, so no network that fits those values
could order its actions at the distances of a 1,000-bit run's goals.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from command_line import OneLineErrorParser, integer_at_least


def margins(q_net, num_bits: int, distance: int, num_samples: int,
            rng: np.random.Generator) -> np.ndarray:
    """``(num_samples,)`` margins min Q(differing bit) - max Q(matching bit) of ``q_net`` at
    random states with goals ``distance`` bits away (1 <= distance < num_bits)."""
    import torch

    states = rng.integers(0, 2, size=(num_samples, num_bits)).astype(np.float32)
    differ = np.zeros((num_samples, num_bits), dtype=bool)
    for row in differ:
        row[rng.choice(num_bits, size=distance, replace=False)] = True
    goals = np.where(differ, 1.0 - states, states).astype(np.float32)
    with torch.no_grad():
        q_values = q_net(torch.from_numpy(np.concatenate([states, goals], axis=1))).numpy()
    lowest_differing = np.where(differ, q_values, np.inf).min(axis=1)
    highest_matching = np.where(differ, -np.inf, q_values).max(axis=1)
    return lowest_differing - highest_matching


def fixed_point_margins(num_bits: int, gamma: float, tolerance: float = 1e-12) -> np.ndarray:
    """The margin at each distance 0..num_bits of the values that the trainer's TD updates
    converge to (see the module docstring); entries 0 and num_bits, where one kind of bit is
    missing, are NaN."""
    distances = np.arange(num_bits + 1)
    values = np.zeros(num_bits + 1)
    while True:
        closer = np.where(distances > 0, np.roll(values, 1), -np.inf)  # value at d - 1
        farther = np.where(distances < num_bits, np.roll(values, -1), -np.inf)  # at d + 1
        reward_closer = np.where(distances == 1, 0.0, -1.0)
        differing = reward_closer + gamma * closer
        matching = -1.0 + gamma * farther
        updated = np.maximum(differing, matching)
        if np.max(np.abs(updated - values)) < tolerance:
            break
        values = updated
    margin = differing - matching
    margin[[0, num_bits]] = np.nan
    return margin


def main(argv: list[str] | None = None) -> int:
    parser = OneLineErrorParser(
        prog="python -m research.action_gap",
        description="The action gap of trained bit-flip networks against the goal distance.",
    )
    parser.add_argument("run_dirs", type=Path, nargs="+", help="run folders holding q_network.pt")
    parser.add_argument("--labels", nargs="+", default=None,
                        help="a legend entry per run (default: the folder names)")
    parser.add_argument("--distances", type=integer_at_least(1), nargs="+", default=None,
                        help="distances in bits (default: 1, 2, 5, 10, 20, 50, ... below n)")
    parser.add_argument("--samples", type=integer_at_least(1), default=200,
                        help="random (state, goal) pairs per distance")
    parser.add_argument("--seed", type=int, default=0, help="seed of the pairs")
    parser.add_argument("--figure", type=Path, default=None,
                        help="also draw the mean margins into this image (.png or .pdf)")
    args = parser.parse_args(argv)
    if args.labels is not None and len(args.labels) != len(args.run_dirs):
        parser.error(f"--labels: give one per run ({len(args.run_dirs)}), "
                     f"got {len(args.labels)}")

    from research.q_networks import load_bit_flip_run

    runs = []
    for run_dir in args.run_dirs:
        try:
            q_net, checkpoint = load_bit_flip_run(run_dir)
        except ValueError as error:
            parser.error(str(error))
        runs.append((q_net, checkpoint["flags"]))
    num_bits = runs[0][1]["num_bits"]
    if any(flags["num_bits"] != num_bits for _, flags in runs):
        parser.error("the runs must have the same --num_bits")
    gammas = sorted({flags["gamma"] for _, flags in runs}, reverse=True)
    distances = args.distances or [k for k in (1, 2, 5, 10, 20, 50, 100, 200, 500)
                                   if k < num_bits] + [num_bits - 1]
    distances = sorted(set(distances))
    if not all(1 <= k < num_bits for k in distances):
        parser.error(f"--distances must lie in [1, {num_bits - 1}] for {num_bits} bits")
    labels = args.labels or [run_dir.name for run_dir in args.run_dirs]

    rng = np.random.default_rng(args.seed)
    fixed_points = {gamma: fixed_point_margins(num_bits, gamma) for gamma in gammas}
    table = {label: [margins(q_net, num_bits, k, args.samples, rng) for k in distances]
             for label, (q_net, _) in zip(labels, runs, strict=True)}
    print(f"margin min Q(differing) - max Q(matching) at {num_bits} bits, {args.samples} pairs "
          "per distance; per run: mean (smallest)")
    print("| distance | " + " | ".join(f"fixed point, gamma {gamma}" for gamma in gammas)
          + " | " + " | ".join(labels) + " |")
    print("|---|" + "---|" * (len(gammas) + len(labels)))
    for index, k in enumerate(distances):
        cells = [f"{fixed_points[gamma][k]:.3g}" for gamma in gammas] + [
            f"{table[label][index].mean():.4g} ({table[label][index].min():.4g})"
            for label in labels]
        print(f"| {k} | " + " | ".join(cells) + " |")

    if args.figure is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        figure, axis = plt.subplots(figsize=(6.4, 4.2))
        every = np.arange(1, num_bits)
        for index, gamma in enumerate(gammas):
            axis.plot(every, fixed_points[gamma][1:num_bits], ("k--", "k-.", "k:")[index % 3],
                      label=f"fixed point of the updates, gamma {gamma}")
        for label in labels:
            axis.plot(distances, [values.mean() for values in table[label]], marker="o",
                      label=label)
        axis.axhline(0.0, color="grey", linewidth=0.8)
        axis.set_xscale("log")
        axis.set_yscale("symlog", linthresh=1e-4)
        axis.set_xlabel("distance from state to goal (bits)")
        axis.set_ylabel("min Q(differing) - max Q(matching)")
        axis.set_title(f"Action gap at {num_bits} bits (below 0: the greedy step is wrong)")
        axis.legend(fontsize=7)
        figure.tight_layout()
        args.figure.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(args.figure, dpi=120)
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

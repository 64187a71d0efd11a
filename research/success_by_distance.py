"""How far a trained bit-flip agent reaches: greedy success rate against start-goal distance.

    python -m research.success_by_distance logs/bit_flip_50bits_future_seed42
    python -m research.success_by_distance logs/bit_flip_100bits_future_seed42 --distances 1 2 4 8
    python -m research.success_by_distance logs/bit_flip_20bits_future_seed42 --num_bits 1000

Training draws goals uniformly, about n/2 bits from the start, and the logged success rate
counts only those. A run that never succeeds there may still reach goals a few bits away: HER
learns from the goals the agent happened to reach, which at first are close to where it
started, and its reach grows outward from there. This script loads the ``q_network.pt`` that
``main.py`` saved, runs greedy episodes of ``n`` steps whose goal is exactly ``k`` bits from the
start, and prints one row per distance ``k``: the success rate, and how many episodes went
round in a loop (a greedy policy that flips a wrong bit often flips it straight back).
``--num_bits`` runs a network whose size does not depend on n (``--q_network bitwise``) at
another number of bits than it was trained on.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from command_line import OneLineErrorParser, integer_at_least


@dataclass
class DistanceResult:
    success_rate: float  # fraction of the episodes that reached the goal
    loop_rate: float  # fraction that came back to a state they had visited: they never succeed


def greedy_episodes_at_distance(env, q_net, distance: int, num_episodes: int) -> DistanceResult:
    """Run ``num_episodes`` greedy episodes whose goal is ``distance`` bits from the start.

    The greedy policy and the environment are both deterministic, so an episode that returns
    to a state it visited before goes round the same loop until it is truncated; it is stopped
    there and counted as a loop (a failure).
    """
    import torch

    successes = loops = 0
    for _ in range(num_episodes):
        observation, _ = env.reset(options={"goal_distance": distance})
        visited = {observation["observation"].tobytes()}
        for _ in range(env.max_steps):
            state_and_goal = np.concatenate(
                [observation["observation"], observation["desired_goal"]]
            )
            with torch.no_grad():
                action = int(q_net(torch.from_numpy(state_and_goal)[None]).argmax())
            observation, _, terminated, truncated, _ = env.step(action)
            if terminated:
                successes += 1
                break
            state = observation["observation"].tobytes()
            if state in visited:
                loops += 1
                break
            visited.add(state)
            if truncated:
                break
    return DistanceResult(successes / num_episodes, loops / num_episodes)


def default_distances(num_bits: int) -> list[int]:
    """1, 2, 4, 8, ... up to n/2 (the typical distance of a training goal), and n/2 itself."""
    distances, distance = [], 1
    while distance < num_bits // 2:
        distances.append(distance)
        distance *= 2
    return distances + [max(1, num_bits // 2)]


def main(argv: list[str] | None = None) -> int:
    parser = OneLineErrorParser(
        prog="python -m research.success_by_distance",
        description="Greedy success rate of a trained bit-flip agent against goal distance.",
    )
    parser.add_argument("run_dir", type=Path, help="run folder holding q_network.pt")
    parser.add_argument("--distances", type=integer_at_least(1), nargs="+", default=None,
                        help="start-goal distances in bits (default: 1, 2, 4, ... n/2)")
    parser.add_argument("--episodes", type=integer_at_least(1), default=100,
                        help="episodes per distance")
    parser.add_argument("--num_bits", type=integer_at_least(1), default=None,
                        help="bits of the episodes (default: the run's); another n needs a "
                             "network that runs at any n")
    parser.add_argument("--seed", type=int, default=0, help="seed of the episodes")
    args = parser.parse_args(argv)

    from bit_flip_env import BitFlipEnv
    from research.q_networks import load_bit_flip_run, runs_at_any_num_bits

    try:
        q_net, checkpoint = load_bit_flip_run(args.run_dir)
    except ValueError as error:
        parser.error(str(error))
    flags = checkpoint["flags"]
    num_bits = flags["num_bits"] if args.num_bits is None else args.num_bits
    if num_bits != flags["num_bits"] and not runs_at_any_num_bits(q_net):
        parser.error(f"--num_bits: this run's {flags.get('q_network', 'mlp')} network has "
                     f"weights for {flags['num_bits']} bits only, got {num_bits}")
    distances = args.distances or default_distances(num_bits)
    for distance in distances:
        if not 1 <= distance <= num_bits:
            parser.error(f"--distances must lie in [1, {num_bits}] for this {num_bits}-bit "
                         f"run, got {distance}")

    env = BitFlipEnv(num_bits)
    env.reset(seed=args.seed)
    print(f"{args.run_dir}: trained at {flags['num_bits']} bits for "
          f"{checkpoint['epochs_completed']} epochs, evaluated at {num_bits} bits, "
          f"{args.episodes} greedy episodes of {env.max_steps} steps per distance")
    print("| goal distance (bits) | success rate | caught in a loop |")
    print("|---|---|---|")
    for distance in distances:
        result = greedy_episodes_at_distance(env, q_net, distance, args.episodes)
        print(f"| {distance} | {result.success_rate:.2f} | {result.loop_rate:.2f} |",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

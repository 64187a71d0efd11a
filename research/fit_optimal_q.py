"""Can the assignment's Q-network learn n-bit flipping at all? Fit it to the exact optimal Q-values.

    python -m research.fit_optimal_q --num_bits 50
    python -m research.fit_optimal_q --num_bits 100 --steps 120000
    python -m research.fit_optimal_q --num_bits 100 --q_network bitwise --hidden_dim 64

When HER fails at large n, either exploration is to blame (the agent never sees the goals it
would learn from) or the network is (it cannot learn the function fast enough even from perfect
data). This script takes exploration out. It trains a Q-network of ``research.q_networks``
(the assignment's ``QNetwork`` unless ``--q_network`` names another) by
regression on the exact optimal Q-values of random states, goals and actions, with the trainer's
batch size, learning rate and discount. Each sample carries the target of one action, as in a
DQN update. Every ``--eval_every`` steps it prints the greedy policy's success rate at several
start-goal distances.

The optimal values are known in closed form. After action ``a`` the state is ``d'`` bits from
the goal (``d - 1`` if bit ``a`` differed, else ``d + 1``), and from there the best policy takes
``d'`` more steps; every step before the one that reaches the goal costs -1, so
``Q*(s, a, g) = -(1 + gamma + ... + gamma^(d' - 1)) = -(1 - gamma^d') / (1 - gamma)``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import torch
from torch import nn

from command_line import OneLineErrorParser, float_in, integer_at_least
from research.q_networks import Q_NETWORKS, build_q_network
from research.success_by_distance import default_distances


def optimal_q_values(distance_after: torch.Tensor, gamma: float) -> torch.Tensor:
    """``Q*`` of an action that leaves the state ``distance_after`` bits from the goal (any
    shape, integer or float); the return of the ``distance_after`` rewards of -1 ahead, the
    last of which is the 0 of reaching the goal."""
    distance_after = distance_after.float()
    if gamma == 1.0:
        return -distance_after
    return -(1.0 - gamma**distance_after) / (1.0 - gamma)


def random_states_and_goals(
    num_bits: int, distances: torch.Tensor, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """Uniformly random float32 states of shape ``(B, num_bits)``, and goals that differ from
    row ``i`` in ``distances[i]`` bits chosen uniformly."""
    batch = distances.shape[0]
    states = torch.randint(0, 2, (batch, num_bits), generator=generator).float()
    # Sorting random numbers gives a uniformly random permutation of the bits per row; the bits
    # holding its values below the row's distance are flipped.
    permutation = torch.rand(batch, num_bits, generator=generator).argsort(dim=1)
    flipped = (permutation < distances[:, None]).float()
    return states, (states + flipped) % 2


def regression_batch(
    num_bits: int, batch_size: int, max_distance: int, gamma: float, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(inputs, actions, targets)``: rows ``concat(state, goal)`` of shape
    ``(batch_size, 2 * num_bits)`` with goals 1 to ``max_distance`` bits away (uniformly), one
    uniformly random action per row (int64) and its optimal Q-value (float32)."""
    distances = torch.randint(1, max_distance + 1, (batch_size,), generator=generator)
    states, goals = random_states_and_goals(num_bits, distances, generator)
    actions = torch.randint(0, num_bits, (batch_size,), generator=generator)
    action_bit_differs = states.gather(1, actions[:, None]) != goals.gather(1, actions[:, None])
    distance_after = torch.where(action_bit_differs.squeeze(1), distances - 1, distances + 1)
    inputs = torch.cat([states, goals], dim=1)
    return inputs, actions, optimal_q_values(distance_after, gamma)


def greedy_success_rate(
    q_net: nn.Module, num_bits: int, distance: int, num_episodes: int,
    generator: torch.Generator,
) -> float:
    """Fraction of ``num_episodes`` greedy episodes of ``num_bits`` steps, from random starts
    with goals ``distance`` bits away, that reach their goal (all run at once as a batch)."""
    return greedy_success_rate_at(q_net, num_bits, torch.full((num_episodes,), distance),
                                  generator)


@torch.no_grad()
def greedy_success_rate_at(
    q_net: nn.Module, num_bits: int, distances: torch.Tensor, generator: torch.Generator
) -> float:
    """As ``greedy_success_rate``, with one episode per entry of ``distances``, its goal that
    many bits from its start."""
    num_episodes = distances.shape[0]
    states, goals = random_states_and_goals(num_bits, distances, generator)
    reached = torch.zeros(num_episodes, dtype=torch.bool)
    rows = torch.arange(num_episodes)
    for _ in range(num_bits):
        actions = q_net(torch.cat([states, goals], dim=1)).argmax(dim=1)
        states[rows, actions] = 1.0 - states[rows, actions]
        # The env ends an episode at the goal; here an episode that got there is just counted.
        reached |= (states == goals).all(dim=1)
        if reached.all():  # nothing left to count
            break
    return reached.float().mean().item()


@dataclass
class FitProgress:
    step: int  # gradient steps taken
    loss: float  # mean squared error of the last eval_every steps
    success_rates: dict[int, float]  # greedy success rate per goal distance
    seconds: float  # wall time since the start


def fit_optimal_q(
    num_bits: int, *, steps: int, eval_every: int, distances: Sequence[int],
    max_distance: int | None = None, hidden_dim: int = 256, batch_size: int = 128,
    lr: float = 1e-3, gamma: float = 0.98, episodes: int = 200, seed: int = 0,
    q_network: str = "mlp",
) -> Iterator[FitProgress]:
    """Regress a fresh Q-network of kind ``q_network`` (see ``research.q_networks.Q_NETWORKS``) on
    optimal Q-values with Adam, yielding its progress every ``eval_every`` steps (and after the
    last step)."""
    torch.set_num_threads(1)  # as in trainer.train: a network this small runs best on one
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    max_distance = num_bits if max_distance is None else max_distance
    q_net = build_q_network(q_network, num_bits, num_bits, hidden_dim)
    optimizer = torch.optim.Adam(q_net.parameters(), lr=lr)
    start = time.perf_counter()
    losses = []
    for step in range(1, steps + 1):
        inputs, actions, targets = regression_batch(num_bits, batch_size, max_distance, gamma,
                                                    generator)
        q_taken = q_net(inputs).gather(1, actions[:, None]).squeeze(1)
        loss = nn.functional.mse_loss(q_taken, targets)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        losses.append(loss.detach())
        if step % eval_every == 0 or step == steps:
            success_rates = {
                distance: greedy_success_rate(q_net, num_bits, distance, episodes, generator)
                for distance in distances
            }
            yield FitProgress(step, torch.stack(losses).mean().item(), success_rates,
                              time.perf_counter() - start)
            losses = []


def main(argv: list[str] | None = None) -> int:
    parser = OneLineErrorParser(
        prog="python -m research.fit_optimal_q",
        description="Fit the assignment's Q-network to exact optimal bit-flip Q-values.",
    )
    parser.add_argument("--num_bits", type=integer_at_least(2), default=50,
                        help="length of the bit vector")
    parser.add_argument("--steps", type=integer_at_least(1), default=40_000,
                        help="gradient steps (1,000 epochs of main.py take 40,000)")
    parser.add_argument("--eval_every", type=integer_at_least(1), default=None,
                        help="steps between evaluations (default: a tenth of --steps)")
    parser.add_argument("--max_distance", type=integer_at_least(1), default=None,
                        help="training goals are 1 to this many bits away (default: num_bits)")
    parser.add_argument("--distances", type=integer_at_least(1), nargs="+", default=None,
                        help="goal distances to evaluate (default: 1, 2, 4, ... n/2)")
    parser.add_argument("--hidden_dim", type=integer_at_least(1), default=256,
                        help="units in the Q-network's hidden layer")
    parser.add_argument("--q_network", choices=list(Q_NETWORKS), default="mlp",
                        help="which Q-network to fit (research.q_networks.Q_NETWORKS)")
    parser.add_argument("--batch_size", type=integer_at_least(1), default=128,
                        help="samples per gradient step")
    parser.add_argument("--lr", type=float_in(0, float("inf"), low_inclusive=False,
                                              high_inclusive=False),
                        default=1e-3, help="Adam learning rate")
    parser.add_argument("--gamma", type=float_in(0, 1, low_inclusive=False, high_inclusive=True),
                        default=0.98, help="discount factor")
    parser.add_argument("--episodes", type=integer_at_least(1), default=200,
                        help="greedy episodes per distance and evaluation")
    parser.add_argument("--seed", type=int, default=0, help="seed of the data and the network")
    args = parser.parse_args(argv)

    num_bits = args.num_bits
    max_distance = num_bits if args.max_distance is None else args.max_distance
    distances = args.distances or default_distances(num_bits)
    if max_distance > num_bits:
        parser.error(f"--max_distance must be at most --num_bits ({num_bits}), got {max_distance}")
    if max(distances) > num_bits:
        parser.error(f"--distances must be at most --num_bits ({num_bits}), got {max(distances)}")

    print(f"{num_bits} bits, goals 1-{max_distance} bits away, {args.q_network} network, "
          f"hidden {args.hidden_dim}, "
          f"batch {args.batch_size}, lr {args.lr:g}; greedy success at each goal distance "
          f"({args.episodes} episodes)")
    columns = " | ".join(f"{d} bit{'s' * (d > 1)}" for d in distances)
    print(f"| step | loss | {columns} | seconds |")
    print("|---" * (len(distances) + 3) + "|")
    progress = fit_optimal_q(
        num_bits, steps=args.steps, eval_every=args.eval_every or max(1, args.steps // 10),
        distances=distances, max_distance=max_distance, hidden_dim=args.hidden_dim,
        batch_size=args.batch_size, lr=args.lr, gamma=args.gamma, episodes=args.episodes,
        seed=args.seed, q_network=args.q_network,
    )
    for row in progress:
        rates = " | ".join(f"{row.success_rates[d]:.2f}" for d in distances)
        print(f"| {row.step} | {row.loss:.3f} | {rates} | {row.seconds:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The research studies' Q-networks: the seven of ``q_network.py`` and two more bitwise ones.

``bitwise_count`` and ``bitwise_relative`` took part in the 100-bit studies of
``research/README.md`` but are no choice of ``main.py --q_network``: they answer questions the
handout does not ask (does the summary's scale matter, does a third bit feature help). The
research scripts pick their networks from ``Q_NETWORKS`` here and load runs with
``load_checkpoint`` here, which rebuilds these two as well.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import nn

import q_network
from q_network import BitwiseQNetwork


class CountingBitwiseQNetwork(BitwiseQNetwork):
    """``BitwiseQNetwork`` whose summary may also be ``"count"``: the number of bits where state
    and goal differ, which grows with n (``"fraction"`` stays in [0, 1])."""

    summaries = (*BitwiseQNetwork.summaries, "count")

    def summarise(self, state: torch.Tensor, goal: torch.Tensor,
                  pair: torch.Tensor) -> torch.Tensor:
        if self.config["summary"] == "count":
            return (state != goal).float().sum(-1, keepdim=True)  # (B, 1)
        return super().summarise(state, goal, pair)


class GoalRelativeBitwiseQNetwork(BitwiseQNetwork):
    """``BitwiseQNetwork`` that sees ``goal_i - state_i`` as a third feature of each bit."""

    def bit_features(self, pairs: torch.Tensor) -> torch.Tensor:
        features = super().bit_features(pairs)  # (4, 2)
        return torch.cat([features, features[:, 1:] - features[:, :1]], dim=1)  # (4, 3)


# Reached only on bit flipping (fit_optimal_q, and main.py refuses every bitwise* name for the
# Sawyer arm), so without q_network's one-action-per-bit check.
VARIANTS: dict[str, Callable[[int, int, int], nn.Module]] = {
    "bitwise_count": lambda n, actions, hidden: CountingBitwiseQNetwork(hidden, summary="count"),
    "bitwise_relative": lambda n, actions, hidden: GoalRelativeBitwiseQNetwork(
        hidden, summary="fraction"),
}
Q_NETWORKS: dict[str, Callable[[int, int, int], nn.Module]] = {**q_network.Q_NETWORKS,
                                                                **VARIANTS}
SAVED_CLASSES: dict[str, type[nn.Module]] = {
    **q_network.SAVED_CLASSES,
    **{cls.__name__: cls for cls in (CountingBitwiseQNetwork, GoalRelativeBitwiseQNetwork)}}


def build_q_network(kind: str, state_dim: int, num_actions: int, hidden_dim: int) -> nn.Module:
    """A fresh Q-network of the kind named ``kind``, a key of ``Q_NETWORKS``."""
    if kind in VARIANTS:
        return VARIANTS[kind](state_dim, num_actions, hidden_dim)
    return q_network.build_q_network(kind, state_dim, num_actions, hidden_dim)


def load_checkpoint(run_dir: str | Path) -> tuple[nn.Module, dict[str, Any]]:
    """``q_network.load_checkpoint`` that also rebuilds the two networks of this module."""
    return q_network.load_checkpoint(run_dir, SAVED_CLASSES)


def load_bit_flip_run(run_dir: str | Path) -> tuple[nn.Module, dict[str, Any]]:
    """The saved network of a bit-flip run and its checkpoint; ``ValueError`` (one line) for a
    folder without one, or a run of another env, where no goal distance is defined."""
    q_net, checkpoint = load_checkpoint(run_dir)
    env = checkpoint["flags"].get("env")
    if env != "bit_flip":
        raise ValueError(f"{run_dir} is a {env!r} run; the goal distance is defined for "
                         "bit_flip only")
    return q_net, checkpoint


def runs_at_any_num_bits(q_net: nn.Module) -> bool:
    """True if no weight of ``q_net`` depends on the number of bits: a bitwise network."""
    return isinstance(q_net, BitwiseQNetwork)

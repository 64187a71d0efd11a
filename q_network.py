"""The goal-conditioned Q-networks: one Q-value per discrete action for a state and a goal.

Read from top to bottom:

1. ``QNetwork``, the assignment's network: one hidden ReLU layer on ``concat(state, goal)``.
2. ``copy_to_target``, DQN's hard target update.
3. The networks of HOMEWORK's optional 100-bit question: ``MLPQNetwork`` (more layers, or the
   goal-relative input) and ``BitwiseQNetwork`` (one small network shared by all bits).
4. ``Q_NETWORKS`` and ``build_q_network``: the names ``main.py --q_network`` offers.
5. ``load_checkpoint``: the trained network of a run folder.

Every network takes a float32 batch of ``concat(state, goal)`` rows and returns a float32
batch of Q-values, one column per action.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from config import DEFAULTS


class QNetwork(nn.Module):
    """Maps a goal-conditioned state to one Q-value per action.

    ==========================  =====================  ========================
    call                        input shape (float32)  output shape (float32)
    ==========================  =====================  ========================
    ``q_net(state_and_goal)``   ``(B, input_dim)``     ``(B, num_actions)``
    ``q_net.hidden(...)``       ``(B, input_dim)``     ``(B, hidden_dim)``
    ``q_net.output(...)``       ``(B, hidden_dim)``    ``(B, num_actions)``
    ==========================  =====================  ========================

    For goal-conditioned RL the input is ``concat(state, goal)``, so ``input_dim`` is twice the
    state size (12 for 6 bits, 4 for the Sawyer arm's xy position and xy goal).
    """

    def __init__(self, input_dim: int, num_actions: int,
                 hidden_dim: int = DEFAULTS.hidden_dim) -> None:
        super().__init__()
        self.hidden = nn.Linear(input_dim, hidden_dim)
        self.output = nn.Linear(hidden_dim, num_actions)

    def forward(self, state_and_goal: torch.Tensor) -> torch.Tensor:
        return self.output(torch.relu(self.hidden(state_and_goal)))


def copy_to_target(q_net: nn.Module, target_net: nn.Module) -> None:
    """Hard target update: overwrite every weight of ``target_net`` with those of ``q_net``."""
    target_net.load_state_dict(q_net.state_dict())


class MLPQNetwork(nn.Module):
    """``num_layers`` hidden ReLU layers of ``hidden_dim`` units on ``concat(state, goal)``, or on
    ``concat(state, goal, goal - state)`` with ``goal_relative=True``.

    ==========================  ======================  ========================
    call                        input shape (float32)   output shape (float32)
    ==========================  ======================  ========================
    ``q_net(state_and_goal)``   ``(B, 2 * state_dim)``  ``(B, num_actions)``
    first hidden layer          ``(B, 2 or 3 * n)``     ``(B, hidden_dim)``
    each further hidden layer   ``(B, hidden_dim)``     ``(B, hidden_dim)``
    ==========================  ======================  ========================

    Its first and last layers are sized for one ``state_dim``, so it runs at that number of
    bits only.
    """

    def __init__(self, state_dim: int, num_actions: int, hidden_dim: int = DEFAULTS.hidden_dim,
                 num_layers: int = 3, goal_relative: bool = False) -> None:
        super().__init__()
        if num_layers < 1:
            raise ValueError(f"num_layers must be >= 1, got {num_layers}")
        self.config = {"state_dim": state_dim, "num_actions": num_actions,
                       "hidden_dim": hidden_dim, "num_layers": num_layers,
                       "goal_relative": goal_relative}
        input_dim = (3 if goal_relative else 2) * state_dim
        layers: list[nn.Module] = []
        for index in range(num_layers):
            layers += [nn.Linear(input_dim if index == 0 else hidden_dim, hidden_dim), nn.ReLU()]
        self.hidden = nn.Sequential(*layers)
        self.output = nn.Linear(hidden_dim, num_actions)

    def forward(self, state_and_goal: torch.Tensor) -> torch.Tensor:
        if self.config["goal_relative"]:
            state, goal = state_and_goal.chunk(2, dim=-1)
            state_and_goal = torch.cat([state_and_goal, goal - state], dim=-1)
        return self.output(self.hidden(state_and_goal))

    def get_extra_state(self) -> dict[str, Any]:
        # Saved in the state dict, so load_checkpoint can rebuild this network from it.
        return {"class": type(self).__name__, **self.config}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        if state != self.get_extra_state():
            raise RuntimeError(f"weights of {state}, not of {self.get_extra_state()}")


class BitwiseQNetwork(nn.Module):
    """A bit-flip Q-network that is equivariant to permutations of the bits: the Q-value of
    flipping bit i is one small network, shared by all bits, applied to bit i's own features.

    Bit i's features are ``(state_i, goal_i)`` (as ±1 with ``centred=True``), followed by a
    ``summary`` of the whole row, the same for every bit of it:

    - ``"none"``: no summary, so each bit sees only itself;
    - ``"fraction"``: the fraction of bits where state and goal differ (in [0, 1] at any n);
    - ``"pooled"``: the mean over the bits of a learned ``pool_dim``-vector embedding of each
      bit's own features (a Deep Sets summary: the network chooses what to count).

    ==========================  ======================  ==========================
    call                        input shape (float32)   output shape (float32)
    ==========================  ======================  ==========================
    ``q_net(state_and_goal)``   ``(B, 2 * n)``          ``(B, n)``, one per bit
    ``q_net.summarise(...)``    three ``(B, n)``        ``(B, S)``
    shared hidden layer         ``(B, 4, F + S)``       ``(B, 4, hidden_dim)``
    shared output               ``(B, 4, hidden_dim)``  ``(B, 4)``
    ==========================  ======================  ==========================

    F is the number of features of one bit (2), S the summary's size (0, 1 or ``pool_dim``).
    The inputs must be bits, 0.0 or 1.0. A bit then has one of four (state_i, goal_i) pairs, so
    the shared network runs once per pair and row (the ``4`` above) and each bit takes its
    pair's value: the same Q-values as running it on every bit, at a cost that does not grow
    with n. No weight depends on n, so a network trained at one number of bits runs at any
    other.
    """

    summaries: tuple[str, ...] = ("none", "fraction", "pooled")

    def __init__(self, hidden_dim: int = 64, summary: str = "fraction", centred: bool = False,
                 pool_dim: int = 16) -> None:
        super().__init__()
        if summary not in self.summaries:
            raise ValueError(f"summary must be one of {', '.join(self.summaries)}, "
                             f"got {summary!r}")
        self.config = {"hidden_dim": hidden_dim, "summary": summary, "centred": centred,
                       "pool_dim": pool_dim}
        # The four (state_i, goal_i) a bit can have, numbered 2 * state_i + goal_i, and the
        # (4, F) features of each, computed once.
        pairs = torch.tensor([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [1.0, 1.0]])
        self.register_buffer("pair_features", self.bit_features(pairs), persistent=False)
        num_features = self.pair_features.shape[1]
        if summary == "pooled":
            self.embed = nn.Linear(num_features, pool_dim)
        # "none" adds nothing, "pooled" a pool_dim-vector, any other summary one number.
        summary_size = {"none": 0, "pooled": pool_dim}.get(summary, 1)
        self.hidden = nn.Linear(num_features + summary_size, hidden_dim)
        self.output = nn.Linear(hidden_dim, 1)

    def bit_features(self, pairs: torch.Tensor) -> torch.Tensor:
        """What the shared network sees of one bit: ``(4, 2)`` float32 ``(state_i, goal_i)``
        pairs -> ``(4, F)`` float32 features, the bits themselves or, centred, as ±1."""
        return 2.0 * pairs - 1.0 if self.config["centred"] else pairs

    def summarise(self, state: torch.Tensor, goal: torch.Tensor,
                  pair: torch.Tensor) -> torch.Tensor:
        """The summary of each row that every bit of it sees (not called for ``"none"``).

        Args:
            state, goal: ``(B, n)`` float32 bits.
            pair: ``(B, n)`` int64, each bit's pair number ``2 * state_i + goal_i``.

        Returns:
            ``(B, S)`` float32.
        """
        if self.config["summary"] == "pooled":
            share = nn.functional.one_hot(pair, 4).float().mean(dim=-2)  # (B, 4)
            return share @ torch.relu(self.embed(self.pair_features))  # (B, pool_dim)
        return (state != goal).float().mean(-1, keepdim=True)  # (B, 1)

    def forward(self, state_and_goal: torch.Tensor) -> torch.Tensor:
        state, goal = state_and_goal.chunk(2, dim=-1)
        pair = (2.0 * state + goal).long()  # (B, n): which of the four pairs each bit is
        features = self.pair_features.expand(*state.shape[:-1], 4, -1)  # (B, 4, F)
        if self.config["summary"] != "none":
            summary = self.summarise(state, goal, pair)  # (B, S)
            features = torch.cat(
                [features, summary.unsqueeze(-2).expand(*features.shape[:-1], -1)], dim=-1)
        q_of_pair = self.output(torch.relu(self.hidden(features))).squeeze(-1)  # (B, 4)
        return q_of_pair.gather(-1, pair)

    def get_extra_state(self) -> dict[str, Any]:
        # Saved in the state dict, so load_checkpoint can rebuild this network from it.
        return {"class": type(self).__name__, **self.config}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        if state != self.get_extra_state():
            raise RuntimeError(f"weights of {state}, not of {self.get_extra_state()}")


def _bitwise(state_dim: int, num_actions: int, hidden_dim: int, **options: Any) -> nn.Module:
    if num_actions != state_dim:
        raise ValueError(f"a bitwise Q-network needs one action per state component (bit "
                         f"flipping); this env has {state_dim} and {num_actions} actions")
    return BitwiseQNetwork(hidden_dim, **options)


# name -> factory(state_dim, num_actions, hidden_dim): the choices of main.py --q_network.
Q_NETWORKS: dict[str, Callable[[int, int, int], nn.Module]] = {
    "mlp": lambda n, actions, hidden: QNetwork(2 * n, actions, hidden),
    "mlp_deep": lambda n, actions, hidden: MLPQNetwork(n, actions, hidden, num_layers=3),
    "mlp_relative": lambda n, actions, hidden: MLPQNetwork(n, actions, hidden, num_layers=1,
                                                           goal_relative=True),
    "bitwise": lambda n, actions, hidden: _bitwise(n, actions, hidden, summary="fraction"),
    "bitwise_centred": lambda n, actions, hidden: _bitwise(n, actions, hidden,
                                                           summary="fraction", centred=True),
    "bitwise_no_summary": lambda n, actions, hidden: _bitwise(n, actions, hidden,
                                                              summary="none"),
    "bitwise_pooled": lambda n, actions, hidden: _bitwise(n, actions, hidden, summary="pooled"),
}


def build_q_network(kind: str, state_dim: int, num_actions: int, hidden_dim: int) -> nn.Module:
    """A fresh Q-network of the kind named ``kind`` (a key of ``Q_NETWORKS``); ``"mlp"`` is
    exactly ``QNetwork(2 * state_dim, num_actions, hidden_dim)``."""
    if kind not in Q_NETWORKS:
        raise ValueError(f"unknown q_network {kind!r}; choose from {', '.join(Q_NETWORKS)}")
    return Q_NETWORKS[kind](state_dim, num_actions, hidden_dim)


# The networks that save their class and sizes in their weights, by class name.
SAVED_CLASSES: dict[str, type[nn.Module]] = {
    cls.__name__: cls for cls in (MLPQNetwork, BitwiseQNetwork)}


def load_checkpoint(run_dir: str | Path, classes: Mapping[str, type[nn.Module]] = SAVED_CLASSES
                    ) -> tuple[nn.Module, dict[str, Any]]:
    """The trained Q-network and the checkpoint dict that ``trainer.train`` saved in ``run_dir``.

    A network of ``classes`` saves its class name and sizes in its weights (as its "extra
    state"), and is rebuilt from them; a ``QNetwork`` is rebuilt with the sizes of its saved
    weights. The file is read with ``weights_only=True``: tensors and plain values only, so
    loading a checkpoint never runs code stored in it. Raises ``ValueError`` with a one-line
    message if ``run_dir`` holds no ``q_network.pt``, or one that is not a plain checkpoint of
    one of these networks.
    """
    checkpoint_path = Path(run_dir) / "q_network.pt"
    if not checkpoint_path.is_file():
        raise ValueError(f"no q_network.pt in {run_dir} (is it a folder main.py wrote?)")
    mismatch = f"{checkpoint_path} does not hold this version's QNetwork weights; train it again"
    try:
        checkpoint = torch.load(checkpoint_path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        raise ValueError(f"{checkpoint_path} holds more than weights and plain values; "
                         "it was not written by main.py") from None
    try:
        weights = checkpoint["q_network"]
        if "_extra_state" in weights:
            config = dict(weights["_extra_state"])
            q_net = classes[config.pop("class")](**config)
        else:
            hidden_dim, input_dim = weights["hidden.weight"].shape
            num_actions = weights["output.weight"].shape[0]
            q_net = QNetwork(input_dim, num_actions, hidden_dim)
        q_net.load_state_dict(weights)
    except (KeyError, RuntimeError, TypeError, ValueError):
        raise ValueError(mismatch) from None
    return q_net, checkpoint

"""action_gap.py: the margin that decides each greedy step, and the values the updates reach."""

import numpy as np
import pytest
import torch
from torch import nn

from q_network import QNetwork
from research.action_gap import fixed_point_margins, main, margins


class ScoresDifferingBits(nn.Module):
    """Q-values ``high`` for every bit where state and goal differ and ``low`` elsewhere."""

    def __init__(self, high: float, low: float) -> None:
        super().__init__()
        self.high, self.low = high, low

    def forward(self, state_and_goal: torch.Tensor) -> torch.Tensor:
        state, goal = state_and_goal.chunk(2, dim=1)
        return torch.where(state != goal, self.high, self.low)


def test_margin_is_the_lowest_differing_value_minus_the_highest_matching_one():
    rng = np.random.default_rng(0)
    for distance in (1, 4, 9):
        assert np.allclose(margins(ScoresDifferingBits(-2.0, -2.5), 10, distance, 20, rng), 0.5)


def test_margin_is_negative_when_a_matching_bit_scores_highest():
    rng = np.random.default_rng(0)
    assert (margins(ScoresDifferingBits(-3.0, -1.0), 10, 3, 20, rng) == -2.0).all()


def test_fixed_point_margin_matches_the_values_worked_out_by_hand():
    gamma = 0.9
    # V(0) = -1 + gamma V(1), V(1) = gamma V(0), V(d) = -1 + gamma V(d - 1) from d = 2 on.
    v = {0: -1 / (1 - gamma ** 2)}
    v[1] = gamma * v[0]
    for d in range(2, 7):
        v[d] = -1 + gamma * v[d - 1]
    expected = [gamma * v[0] - (-1 + gamma * v[2])] + [
        (-1 + gamma * v[d - 1]) - (-1 + gamma * v[d + 1]) for d in range(2, 6)]
    margin = fixed_point_margins(6, gamma)
    assert np.isnan(margin[0]) and np.isnan(margin[6])
    assert np.allclose(margin[1:6], expected)


def test_fixed_point_margin_shrinks_about_as_gamma_to_the_distance():
    margin = fixed_point_margins(1000, 0.98)
    assert margin[500] < 1e-4 < margin[100]
    assert np.allclose(margin[201:401] / margin[200:400], 0.98)


def test_runs_of_different_sizes_are_refused_with_one_line(tmp_path, capsys):
    for name, num_bits in (("a", 4), ("b", 5)):
        folder = tmp_path / name
        folder.mkdir()
        net = QNetwork(2 * num_bits, num_bits, hidden_dim=8)
        torch.save({"q_network": net.state_dict(), "epochs_completed": 1,
                    "flags": {"env": "bit_flip", "num_bits": num_bits, "gamma": 0.98,
                              "q_network": "mlp", "hidden_dim": 8}}, folder / "q_network.pt")
    with pytest.raises(SystemExit) as stop:
        main([str(tmp_path / "a"), str(tmp_path / "b")])
    assert stop.value.code == 2
    [error] = capsys.readouterr().err.strip().splitlines()
    assert "the same --num_bits" in error

"""research/q_networks.py: the two research-only bitwise networks, built, checked and loaded."""

import pytest
import torch

import q_network
from research.q_networks import (
    Q_NETWORKS,
    VARIANTS,
    build_q_network,
    load_checkpoint,
    runs_at_any_num_bits,
)


def test_the_table_holds_main_py_s_networks_and_the_two_variants():
    assert set(Q_NETWORKS) == set(q_network.Q_NETWORKS) | {"bitwise_count", "bitwise_relative"}


def test_the_variants_are_no_choice_of_the_handout():
    assert not set(VARIANTS) & set(q_network.Q_NETWORKS)


def random_bits(batch, num_bits, seed):
    generator = torch.Generator().manual_seed(seed)
    return torch.randint(0, 2, (batch, 2 * num_bits), generator=generator).float()


def per_bit_reference(net, states_and_goals, count, goal_relative):
    """The shared network run on every bit's own features, one bit at a time."""
    state, goal = states_and_goals.chunk(2, dim=1)
    differ = (state != goal).float()
    summary = differ.sum(dim=1, keepdim=True) if count else differ.mean(dim=1, keepdim=True)
    columns = []
    for i in range(state.shape[1]):
        s, g = state[:, i:i + 1], goal[:, i:i + 1]
        features = [s, g] + ([g - s] if goal_relative else []) + [summary]
        columns.append(net.output(torch.relu(net.hidden(torch.cat(features, dim=1)))))
    return torch.cat(columns, dim=1)


@pytest.mark.parametrize(("kind", "count", "goal_relative"), [
    ("bitwise_count", True, False), ("bitwise_relative", False, True)])
def test_a_variant_gives_each_bit_its_shared_networks_value(kind, count, goal_relative):
    torch.manual_seed(0)
    net = build_q_network(kind, 8, 8, 16)
    states_and_goals = random_bits(20, 8, seed=1)
    torch.testing.assert_close(net(states_and_goals),
                               per_bit_reference(net, states_and_goals, count, goal_relative))


@pytest.mark.parametrize("kind", list(VARIANTS))
def test_permuting_the_bits_permutes_a_variants_q_values(kind):
    torch.manual_seed(0)
    net = build_q_network(kind, 9, 9, 16)
    states_and_goals = random_bits(32, 9, seed=2)
    permutation = torch.randperm(9, generator=torch.Generator().manual_seed(3))
    permuted = torch.cat([states_and_goals[:, :9][:, permutation],
                          states_and_goals[:, 9:][:, permutation]], dim=1)
    torch.testing.assert_close(net(permuted), net(states_and_goals)[:, permutation])


@pytest.mark.parametrize("kind", list(VARIANTS))
def test_load_checkpoint_rebuilds_a_variant(tmp_path, kind):
    torch.manual_seed(0)
    saved = build_q_network(kind, 6, 6, 16)
    torch.save({"q_network": saved.state_dict()}, tmp_path / "q_network.pt")
    loaded, _ = load_checkpoint(tmp_path)
    assert type(loaded) is type(saved)
    x = random_bits(4, 6, seed=4)
    assert torch.equal(loaded(x), saved(x))


def test_the_handouts_load_checkpoint_refuses_a_variant_in_one_line(tmp_path):
    saved = build_q_network("bitwise_count", 6, 6, 16)
    torch.save({"q_network": saved.state_dict()}, tmp_path / "q_network.pt")
    with pytest.raises(ValueError, match="does not hold this version's QNetwork weights"):
        q_network.load_checkpoint(tmp_path)


def test_the_handouts_bitwise_network_has_no_count_summary():
    with pytest.raises(ValueError, match="summary must be one of none, fraction, pooled"):
        q_network.BitwiseQNetwork(16, summary="count")


@pytest.mark.parametrize(("kind", "any_num_bits"), [
    ("bitwise", True), ("bitwise_count", True), ("mlp", False), ("mlp_relative", False)])
def test_only_a_bitwise_network_runs_at_any_number_of_bits(kind, any_num_bits):
    assert runs_at_any_num_bits(build_q_network(kind, 6, 6, 16)) is any_num_bits

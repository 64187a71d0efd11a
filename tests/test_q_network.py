"""The Q-networks' shapes and symmetries, the hard target update and loading a saved network."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch

import trainer
from bit_flip_env import BitFlipEnv
from config import TrainConfig
from q_network import (
    Q_NETWORKS,
    BitwiseQNetwork,
    QNetwork,
    build_q_network,
    copy_to_target,
    load_checkpoint,
)

slow = pytest.mark.slow  # trains or runs main.py: more than a few seconds

REPO = Path(__file__).resolve().parents[1]
BITWISE = [kind for kind in Q_NETWORKS if kind.startswith("bitwise")]
MLPS = [kind for kind in Q_NETWORKS if kind.startswith("mlp")]
student_code = pytest.mark.student_code


def test_maps_a_batch_of_states_and_goals_to_one_value_per_action():
    net = QNetwork(input_dim=12, num_actions=6)
    assert net(torch.zeros(5, 12)).shape == (5, 6)


def test_has_one_hidden_relu_layer_of_the_requested_width():
    net = QNetwork(input_dim=4, num_actions=4, hidden_dim=32)
    linear = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linear] == [(4, 32), (32, 4)]
    x = torch.randn(16, 4)
    hidden = net.hidden(x)
    assert torch.allclose(net(x), net.output(hidden.clamp(min=0.0)))


def test_copy_to_target_makes_the_networks_equal_and_independent():
    torch.manual_seed(0)
    q_net, target_net = QNetwork(4, 3), QNetwork(4, 3)
    x = torch.randn(8, 4)
    assert not torch.equal(q_net(x), target_net(x))
    copy_to_target(q_net, target_net)
    assert torch.equal(q_net(x), target_net(x))
    with torch.no_grad():
        next(q_net.parameters()).add_(1.0)
    assert not torch.equal(q_net(x), target_net(x))


def test_load_checkpoint_rebuilds_the_saved_network_with_its_sizes(tmp_path):
    torch.manual_seed(0)
    saved = QNetwork(input_dim=10, num_actions=5, hidden_dim=24)
    torch.save({"q_network": saved.state_dict(), "flags": {"env": "bit_flip"}},
               tmp_path / "q_network.pt")
    loaded, checkpoint = load_checkpoint(tmp_path)
    x = torch.randn(3, 10)
    assert torch.equal(loaded(x), saved(x))
    assert checkpoint["flags"] == {"env": "bit_flip"}


def test_load_checkpoint_names_a_folder_without_a_checkpoint(tmp_path):
    with pytest.raises(ValueError, match="no q_network.pt"):
        load_checkpoint(tmp_path)


def test_load_checkpoint_rejects_weights_of_another_network(tmp_path):
    torch.save({"q_network": {"layer.weight": torch.zeros(2, 2)}}, tmp_path / "q_network.pt")
    with pytest.raises(ValueError, match="does not hold this version's QNetwork weights"):
        load_checkpoint(tmp_path)


class NotAWeight:
    """Stands for any object a tampered checkpoint might carry: unpickling it would run code."""


def test_load_checkpoint_refuses_a_file_holding_objects_other_than_plain_values(tmp_path):
    torch.save({"q_network": QNetwork(4, 2).state_dict(), "flags": NotAWeight()},
               tmp_path / "q_network.pt")
    with pytest.raises(ValueError, match="more than weights and plain values"):
        load_checkpoint(tmp_path)


def test_the_mlp_kind_is_the_assignment_network_with_the_same_initial_weights():
    torch.manual_seed(0)
    built = build_q_network("mlp", 6, 6, 32)
    torch.manual_seed(0)
    assignment = QNetwork(12, 6, 32)
    assert type(built) is QNetwork
    assert built.state_dict().keys() == assignment.state_dict().keys()
    assert all(torch.equal(built.state_dict()[k], assignment.state_dict()[k])
               for k in assignment.state_dict())


@pytest.mark.parametrize("kind", list(Q_NETWORKS))
def test_each_network_maps_a_batch_to_one_value_per_bit(kind):
    net = build_q_network(kind, 7, 7, 16)
    states_and_goals = torch.randint(0, 2, (5, 14)).float()
    assert net(states_and_goals).shape == (5, 7)


def random_bits_and_permutation(num_bits, batch, seed):
    generator = torch.Generator().manual_seed(seed)
    states_and_goals = torch.randint(0, 2, (batch, 2 * num_bits), generator=generator).float()
    permutation = torch.randperm(num_bits, generator=generator)
    # The same permutation of the state's bits and of the goal's.
    permuted = torch.cat([states_and_goals[:, :num_bits][:, permutation],
                          states_and_goals[:, num_bits:][:, permutation]], dim=1)
    return states_and_goals, permuted, permutation


@pytest.mark.parametrize("kind", BITWISE)
def test_permuting_the_bits_permutes_the_q_values_of_a_bitwise_network(kind):
    torch.manual_seed(0)
    net = build_q_network(kind, 9, 9, 16)
    states_and_goals, permuted, permutation = random_bits_and_permutation(9, 32, seed=1)
    torch.testing.assert_close(net(permuted), net(states_and_goals)[:, permutation])


@pytest.mark.parametrize("kind", MLPS)
def test_an_mlp_is_not_equivariant_until_it_learns_to_be(kind):
    # What the bitwise networks are built to assume, an MLP has to learn from data.
    torch.manual_seed(0)
    net = build_q_network(kind, 9, 9, 16)
    states_and_goals, permuted, permutation = random_bits_and_permutation(9, 32, seed=1)
    assert not torch.allclose(net(permuted), net(states_and_goals)[:, permutation])


def per_bit_reference(net: BitwiseQNetwork, states_and_goals: torch.Tensor) -> torch.Tensor:
    """The shared network run on every bit's own features, one bit at a time."""
    state, goal = states_and_goals.chunk(2, dim=1)
    config = net.config
    differ = (state != goal).float()
    columns = []
    for i in range(state.shape[1]):
        s, g = state[:, i:i + 1], goal[:, i:i + 1]
        if config["centred"]:
            s, g = 2 * s - 1, 2 * g - 1
        features = [s, g]
        if config["summary"] == "fraction":
            features.append(differ.mean(dim=1, keepdim=True))
        elif config["summary"] == "pooled":
            s_all, g_all = state, goal
            if config["centred"]:
                s_all, g_all = 2 * s_all - 1, 2 * g_all - 1
            every = torch.stack([s_all, g_all], dim=-1)
            features.append(torch.relu(net.embed(every)).mean(dim=1))
        hidden = torch.relu(net.hidden(torch.cat(features, dim=1)))
        columns.append(net.output(hidden))
    return torch.cat(columns, dim=1)


@pytest.mark.parametrize("kind", BITWISE)
def test_a_bitwise_network_gives_each_bit_its_shared_networks_value(kind):
    torch.manual_seed(0)
    net = build_q_network(kind, 8, 8, 16)
    states_and_goals = torch.randint(0, 2, (20, 16)).float()
    torch.testing.assert_close(net(states_and_goals), per_bit_reference(net, states_and_goals))


@pytest.mark.parametrize("kind", list(Q_NETWORKS))
def test_load_checkpoint_rebuilds_each_kind_of_network(tmp_path, kind):
    torch.manual_seed(0)
    saved = build_q_network(kind, 6, 6, 16)
    torch.save({"q_network": saved.state_dict(), "flags": {"q_network": kind}},
               tmp_path / "q_network.pt")
    loaded, _ = load_checkpoint(tmp_path)
    assert type(loaded) is type(saved)
    x = torch.randint(0, 2, (4, 12)).float()
    assert torch.equal(loaded(x), saved(x))


def test_a_bitwise_network_saved_at_6_bits_runs_at_50(tmp_path):
    torch.save({"q_network": build_q_network("bitwise", 6, 6, 16).state_dict()},
               tmp_path / "q_network.pt")
    loaded, _ = load_checkpoint(tmp_path)
    assert loaded(torch.randint(0, 2, (3, 100)).float()).shape == (3, 50)


@pytest.mark.parametrize("kind", MLPS)
def test_an_mlp_has_weights_for_one_number_of_bits_only(kind):
    net = build_q_network(kind, 6, 6, 16)
    with pytest.raises(RuntimeError):
        net(torch.zeros(1, 100))


def test_load_checkpoint_rejects_saved_sizes_that_do_not_fit_the_weights(tmp_path):
    weights = build_q_network("bitwise", 6, 6, 16).state_dict()
    weights["_extra_state"] = dict(weights["_extra_state"], hidden_dim=32)
    torch.save({"q_network": weights}, tmp_path / "q_network.pt")
    with pytest.raises(ValueError, match="does not hold this version's QNetwork weights"):
        load_checkpoint(tmp_path)


def test_an_unknown_kind_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="unknown q_network 'cnn'; choose from mlp, "):
        build_q_network("cnn", 4, 4, 8)


def test_a_bitwise_network_needs_one_action_per_bit():
    with pytest.raises(ValueError, match="one action per state component"):
        build_q_network("bitwise", 4, 3, 8)


def test_main_offers_exactly_the_networks_q_network_builds():
    from config import Q_NETWORKS as CHOICES

    assert CHOICES == tuple(Q_NETWORKS)
    assert TrainConfig.q_network == "mlp"


def test_main_refuses_a_bitwise_network_for_the_sawyer_arm_in_one_line(tmp_path):
    result = subprocess.run(
        [sys.executable, "main.py", "--env", "sawyer_reach", "--q_network", "bitwise",
         "--log_dir", str(tmp_path)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.splitlines() == [
        "main.py: error: argument --q_network: bitwise scores one action per bit; bit_flip only"]


def train_six_bits(tmp_path, name, **options):
    # 'final' draws no random numbers, so two runs in one process match whatever random source
    # the student's relabeling uses.
    config = TrainConfig(num_bits=6, num_epochs=4, her_type="final", random_seed=3, **options)
    return trainer.train(BitFlipEnv(6), tmp_path / name, config, steps_per_episode=6,
                         progress=False)


@slow
@student_code
def test_the_default_network_trains_exactly_as_the_assignment_network_did(tmp_path, monkeypatch):
    default = train_six_bits(tmp_path, "default")

    def assignment_construction(kind, state_dim, num_actions, hidden_dim):
        assert kind == "mlp"
        return QNetwork(2 * state_dim, num_actions, hidden_dim)  # the line train used to have

    monkeypatch.setattr(trainer, "build_q_network", assignment_construction)
    before = train_six_bits(tmp_path, "before")
    logged = [(s.success_rate, s.total_reward, s.td_loss, s.env_steps) for s in default.history]
    assert logged == [(s.success_rate, s.total_reward, s.td_loss, s.env_steps)
                      for s in before.history]


@student_code
def test_train_builds_the_network_it_is_asked_for_and_saves_it(tmp_path):
    result = train_six_bits(tmp_path, "bitwise", q_network="bitwise", hidden_dim=8)
    assert isinstance(result.q_net, BitwiseQNetwork)
    loaded, _ = load_checkpoint(tmp_path / "bitwise")
    x = torch.randint(0, 2, (3, 12)).float()
    assert torch.equal(loaded(x), result.q_net(x))

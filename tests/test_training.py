"""End-to-end training: HER learns, runs are reproducible, the logs hold the handout's tags."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from bit_flip_env import BitFlipEnv
from config import TrainConfig
from q_network import QNetwork
from trainer import EpsilonGreedy, advantage_learning_targets, configure_torch, train

student_code = pytest.mark.student_code  # trains, so it runs the students' code

slow = pytest.mark.slow  # trains or runs main.py: more than a few seconds

REPO = Path(__file__).resolve().parent.parent
HANDOUT_TAGS = {"eval_metrics/total_reward", "eval_metrics/success_rate", "train_metrics/td_loss"}


def read_scalars(run_dir):
    events = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in
            events.Tags()["scalars"]}


def train_bits(tmp_path, name, num_bits, num_epochs, her_type, seed=42, **settings):
    config = TrainConfig(num_bits=num_bits, num_epochs=num_epochs, her_type=her_type,
                         random_seed=seed, **settings)
    configure_torch(config.device)  # as main.py does
    return train(BitFlipEnv(num_bits), tmp_path / name, config, steps_per_episode=num_bits,
                 progress=False)


@slow
@student_code
def test_six_bits_with_final_reaches_full_success_within_100_epochs(tmp_path):
    result = train_bits(tmp_path, "run", 6, 100, "final")
    success = [s.success_rate for s in result.history]
    assert max(success) == 1.0
    assert np.mean(success[-10:]) >= 0.9


@slow
@student_code
def test_no_hindsight_on_15_bits_stays_at_zero_success(tmp_path):
    result = train_bits(tmp_path, "run", 15, 50, "no_hindsight")
    assert [s.success_rate for s in result.history] == [0.0] * 50
    assert all(s.total_reward == -16 * 15 for s in result.history)


@slow
@student_code
@pytest.mark.parametrize("her_type", ["final", "future", "random"])
def test_same_command_gives_identical_scalars(tmp_path, her_type):
    # Each run in a process of its own, as a student runs main.py twice: a random source the
    # seed reaches, or one seeded at import, repeats exactly.
    logged = []
    for name in ("a", "b"):
        done = subprocess.run([sys.executable, "main.py", "--num_bits", "5", "--num_epochs", "8",
                               "--her_type", her_type, "--log_dir", str(tmp_path / name)],
                              cwd=REPO, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        (run_dir,) = (tmp_path / name).iterdir()
        logged.append(read_scalars(run_dir))
    for tag in HANDOUT_TAGS:
        assert logged[0][tag] == logged[1][tag], tag


@student_code
def test_different_seeds_give_different_runs(tmp_path):
    first = train_bits(tmp_path, "a", 5, 5, "future", seed=1)
    second = train_bits(tmp_path, "b", 5, 5, "future", seed=2)
    assert [s.td_loss for s in first.history] != [s.td_loss for s in second.history]


@student_code
def test_logs_the_handout_tags_once_per_epoch(tmp_path):
    train_bits(tmp_path, "run", 4, 6, "final")
    scalars = read_scalars(tmp_path / "run")
    assert HANDOUT_TAGS <= set(scalars)
    assert {"timing/epoch_seconds", "timing/env_steps"} <= set(scalars)
    for tag in HANDOUT_TAGS:
        assert [step for step, _ in scalars[tag]] == list(range(6))


@student_code
def test_logged_values_are_the_epoch_statistics(tmp_path):
    result = train_bits(tmp_path, "run", 4, 5, "final")
    scalars = read_scalars(tmp_path / "run")
    for stats in result.history:
        assert scalars["eval_metrics/success_rate"][stats.epoch][1] == pytest.approx(
            stats.success_rate)
        assert scalars["eval_metrics/total_reward"][stats.epoch][1] == pytest.approx(
            stats.total_reward)
        assert 0.0 <= stats.success_rate <= 1.0
        assert -16 * 4 <= stats.total_reward <= -16


@student_code
def test_log_interval_thins_the_scalars_but_keeps_the_last_epoch(tmp_path):
    train_bits(tmp_path, "run", 4, 7, "final", log_interval=3)
    steps = [step for step, _ in read_scalars(tmp_path / "run")["eval_metrics/success_rate"]]
    assert steps == [0, 3, 6]


@student_code
def test_saves_the_trained_network_with_its_flags(tmp_path):
    result = train_bits(tmp_path, "run", 4, 3, "future")
    checkpoint = torch.load(result.checkpoint_path, weights_only=False)
    assert checkpoint["epochs_completed"] == 3
    assert checkpoint["flags"]["her_type"] == "future"
    net = QNetwork(8, 4, checkpoint["flags"]["hidden_dim"])
    net.load_state_dict(checkpoint["q_network"])
    x = torch.rand(3, 8)
    assert torch.equal(net(x), result.q_net(x))
    assert (tmp_path / "run" / "config.json").exists()


def test_epsilon_greedy_acts_randomly_at_rate_epsilon():
    torch.manual_seed(0)
    net = QNetwork(4, 4)
    greedy = net(torch.zeros(1, 4)).argmax().item()
    explorer = EpsilonGreedy(net, epsilon=0.4, seed=0)
    actions = explorer(torch.zeros(20000, 4)).argmax(dim=1)
    # Greedy with probability 0.6, plus 0.4 / 4 when the random action happens to be greedy.
    assert (actions == greedy).float().mean().item() == pytest.approx(0.7, abs=0.02)
    counts = torch.bincount(actions, minlength=4).float()
    others = [counts[a].item() / 20000 for a in range(4) if a != greedy]
    assert others == pytest.approx([0.1, 0.1, 0.1], abs=0.015)


def test_epsilon_zero_explorer_is_the_greedy_network():
    net = QNetwork(4, 3)
    x = torch.rand(50, 4)
    assert torch.equal(EpsilonGreedy(net, epsilon=0.0, seed=0)(x), net(x))


@student_code
def test_exploring_runs_log_separate_greedy_episodes_and_are_reproducible(tmp_path):
    first = train_bits(tmp_path, "a", 5, 6, "final", epsilon=0.3)
    second = train_bits(tmp_path, "b", 5, 6, "final", epsilon=0.3)
    assert [(s.success_rate, s.td_loss) for s in first.history] == [
        (s.success_rate, s.td_loss) for s in second.history]
    greedy = train_bits(tmp_path, "c", 5, 6, "final")
    assert [s.td_loss for s in first.history] != [s.td_loss for s in greedy.history]
    for stats in first.history:
        assert -16 * 5 <= stats.total_reward <= -16  # 16 evaluation episodes, as without it


class FixedQValues(torch.nn.Module):
    """A network whose Q-values are the given rows, whatever the input."""

    def __init__(self, rows):
        super().__init__()
        self.rows = torch.tensor(rows)

    def forward(self, observations):
        return self.rows[: observations.shape[0]]


def test_advantage_learning_keeps_the_best_actions_target_and_lowers_the_others():
    target_net = FixedQValues([[-1.0, -3.0, -2.0], [-5.0, -4.0, -4.5]])
    observations = torch.zeros(2, 6)
    targets = torch.tensor([-2.0, -7.0])
    for actions, expected in ([[0, 1], [-2.0, -7.0]],  # both the best: unchanged
                              [[1, 2], [-2.0 - 0.5 * 2.0, -7.0 - 0.5 * 0.5]]):
        got = advantage_learning_targets(target_net, observations, torch.tensor(actions),
                                         targets, alpha=0.5)
        assert torch.allclose(got, torch.tensor(expected))


@student_code
def test_advantage_learning_changes_the_updates_and_repeats_exactly(tmp_path):
    first = train_bits(tmp_path, "a", 5, 6, "final", advantage_learning=0.9)
    second = train_bits(tmp_path, "b", 5, 6, "final", advantage_learning=0.9)
    assert [s.td_loss for s in first.history] == [s.td_loss for s in second.history]
    plain = train_bits(tmp_path, "c", 5, 6, "final")
    assert [s.td_loss for s in first.history] != [s.td_loss for s in plain.history]


@student_code
def test_config_json_records_every_setting_of_a_direct_train_call(tmp_path):
    train_bits(tmp_path, "run", 4, 2, "final", q_network="mlp_deep")
    recorded = json.loads((tmp_path / "run" / "config.json").read_text())
    settings = TrainConfig(num_bits=4, num_epochs=2, her_type="final", random_seed=42,
                           q_network="mlp_deep").to_dict()
    assert {name: recorded[name] for name in settings} == settings
    assert (recorded["steps_per_episode"], recorded["buffer_dtype"]) == (4, "float32")


@student_code
def test_train_leaves_the_processes_torch_settings_alone(tmp_path):
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        train(BitFlipEnv(3), tmp_path / "run", TrainConfig(num_epochs=1), steps_per_episode=3,
              progress=False)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(threads)

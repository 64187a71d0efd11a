"""success_by_distance.py: how far a trained bit-flip agent reaches, and clear errors."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch import nn

from bit_flip_env import BitFlipEnv
from research.success_by_distance import default_distances, greedy_episodes_at_distance

pytestmark = pytest.mark.slow  # trains networks: seconds each

REPO = Path(__file__).resolve().parents[2]


class PerfectQNetwork(nn.Module):
    """Q-values 1 for every bit where state and goal differ, 0 elsewhere: the optimal greedy
    policy."""

    def forward(self, state_and_goal: torch.Tensor) -> torch.Tensor:
        state, goal = state_and_goal.chunk(2, dim=1)
        return (state != goal).float()


class AlwaysFlipBitZero(nn.Module):
    def forward(self, state_and_goal: torch.Tensor) -> torch.Tensor:
        q_values = torch.zeros(state_and_goal.shape[0], state_and_goal.shape[1] // 2)
        q_values[:, 0] = 1.0
        return q_values


def run_script(*args):
    return subprocess.run([sys.executable, "-m", "research.success_by_distance", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("distance", [1, 3, 8])
def test_the_optimal_policy_reaches_every_distance(distance):
    env = BitFlipEnv(num_bits=8)
    env.reset(seed=0)
    result = greedy_episodes_at_distance(env, PerfectQNetwork(), distance, num_episodes=20)
    assert (result.success_rate, result.loop_rate) == (1.0, 0.0)


def test_a_policy_that_flips_one_bit_reaches_only_goals_that_differ_in_that_bit():
    env = BitFlipEnv(num_bits=4)
    env.reset(seed=0)
    # At distance 1 it succeeds when bit 0 is the differing bit (1 in 4); from 2 bits away,
    # flipping bit 0 back and forth never reaches the goal.
    one_bit_away = greedy_episodes_at_distance(env, AlwaysFlipBitZero(), 1, num_episodes=400)
    assert 0.1 < one_bit_away.success_rate < 0.4
    two_bits_away = greedy_episodes_at_distance(env, AlwaysFlipBitZero(), 2, num_episodes=50)
    assert two_bits_away.success_rate == 0.0


def test_episodes_that_revisit_a_state_are_counted_as_loops():
    env = BitFlipEnv(num_bits=4)
    env.reset(seed=0)
    # Flipping bit 0 twice returns to the start: every failed episode is a loop.
    result = greedy_episodes_at_distance(env, AlwaysFlipBitZero(), 1, num_episodes=100)
    assert result.success_rate + result.loop_rate == 1.0 and result.loop_rate > 0.5


def test_an_episode_that_runs_out_of_steps_without_looping_is_no_loop():
    class FlipBitsInTurn(nn.Module):
        """Flips bits 0, 1, 2, ... in turn (counting its calls): n steps of distinct bits never
        revisit a state."""

        def __init__(self):
            super().__init__()
            self.calls = 0

        def forward(self, state_and_goal):
            q_values = torch.zeros(1, state_and_goal.shape[1] // 2)
            q_values[0, self.calls % q_values.shape[1]] = 1.0
            self.calls += 1
            return q_values

    env = BitFlipEnv(num_bits=6)
    env.reset(seed=0)
    # A goal 3 bits away is reached only if the first 3 bits flipped are the 3 that differ.
    result = greedy_episodes_at_distance(env, FlipBitsInTurn(), 3, num_episodes=40)
    assert result.loop_rate == 0.0 and result.success_rate < 0.5


def test_default_distances_double_up_to_half_the_bits():
    assert default_distances(100) == [1, 2, 4, 8, 16, 32, 50]
    assert default_distances(6) == [1, 2, 3]
    assert default_distances(1) == [1]


@pytest.fixture(scope="module")
def bit_flip_run(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("logs")
    result = subprocess.run(
        [sys.executable, "main.py", "--num_bits", "6", "--num_epochs", "2", "--her_type",
         "future", "--log_dir", str(log_dir), "--run_name", "run"],
        cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return log_dir / "run"


@pytest.mark.student_code  # trains, so it runs the students' code (tests/conftest.py)
def test_prints_one_row_per_distance_for_a_saved_run(bit_flip_run):
    result = run_script(str(bit_flip_run), "--episodes", "5")
    assert result.returncode == 0, result.stderr
    rows = [line for line in result.stdout.splitlines() if line.startswith("| ") and
            line[2].isdigit()]
    assert [row.split("|")[1].strip() for row in rows] == ["1", "2", "3"]
    for row in rows:
        success, loops = float(row.split("|")[2]), float(row.split("|")[3])
        assert 0.0 <= success <= 1.0 and 0.0 <= loops <= 1.0 - success


@pytest.mark.student_code
def test_same_seed_gives_the_same_table(bit_flip_run):
    first = run_script(str(bit_flip_run), "--episodes", "10", "--seed", "3")
    second = run_script(str(bit_flip_run), "--episodes", "10", "--seed", "3")
    assert first.returncode == 0 and first.stdout == second.stdout


@pytest.mark.student_code
def test_distance_beyond_the_number_of_bits_exits_2_with_one_line(bit_flip_run):
    result = run_script(str(bit_flip_run), "--distances", "7")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "[1, 6]" in lines[0], result.stderr


@pytest.mark.parametrize(("args", "complaint"), [
    (["no_such_run"], "no q_network.pt"),
    (["no_such_run", "--episodes", "0"], "--episodes"),
    (["no_such_run", "--distances", "two"], "--distances"),
])
def test_bad_input_exits_2_with_one_line(args, complaint):
    result = run_script(*args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and complaint in lines[0], result.stderr
    assert "Traceback" not in result.stderr


@pytest.fixture(scope="module")
def bitwise_run(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("logs")
    result = subprocess.run(
        [sys.executable, "main.py", "--num_bits", "6", "--num_epochs", "2", "--her_type",
         "future", "--q_network", "bitwise", "--hidden_dim", "8", "--log_dir", str(log_dir),
         "--run_name", "run"],
        cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return log_dir / "run"


@pytest.mark.student_code
def test_a_bitwise_run_is_evaluated_at_another_number_of_bits(bitwise_run):
    result = run_script(str(bitwise_run), "--num_bits", "40", "--episodes", "3")
    assert result.returncode == 0, result.stderr
    assert "trained at 6 bits" in result.stdout and "evaluated at 40 bits" in result.stdout
    rows = [line for line in result.stdout.splitlines() if line.startswith("| ") and
            line[2].isdigit()]
    assert [row.split("|")[1].strip() for row in rows] == ["1", "2", "4", "8", "16", "20"]


@pytest.mark.student_code
def test_an_mlp_run_refuses_another_number_of_bits_in_one_line(bit_flip_run):
    result = run_script(str(bit_flip_run), "--num_bits", "40")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "weights for 6 bits only, got 40" in lines[0], result.stderr

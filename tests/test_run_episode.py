"""``run_episode``: greedy actions, episode ends, success at any step, float32 transitions."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from bit_flip_env import BitFlipEnv
from q_network import QNetwork
from run_episode import run_episode

pytestmark = pytest.mark.student_code  # every test here runs run_episode (tests/conftest.py)


class ScriptedEnv(gym.Env):
    """A goal env with a scripted course: state t is (t, 0), the goal is (0, 2.5).

    ``success_at`` lists the steps (1-based) whose new state counts as successful; the episode
    terminates there only if ``terminate_on_success``. It is truncated after ``max_steps``.
    Observations are float64 on purpose: transitions must still hold float32.
    """

    def __init__(self, success_at=(), terminate_on_success=True, max_steps=100, num_actions=4):
        self.observation_space = gym.spaces.Dict({
            key: gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
            for key in ("observation", "achieved_goal", "desired_goal")
        })
        self.action_space = gym.spaces.Discrete(num_actions)
        self.success_at = set(success_at)
        self.terminate_on_success = terminate_on_success
        self.max_steps = max_steps
        self.actions = []

    def _observation(self):
        state = np.array([float(self.t), 0.0])
        return {"observation": state, "achieved_goal": state.copy(),
                "desired_goal": np.array([0.0, 2.5])}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.actions = []
        return self._observation(), {"successful_this_state": False, "is_success": False}

    def step(self, action):
        self.actions.append(action)
        self.t += 1
        success = self.t in self.success_at
        reward = 0.0 if success else -float(self.t)
        terminated = success and self.terminate_on_success
        truncated = self.t >= self.max_steps
        info = {"successful_this_state": success, "is_success": success}
        return self._observation(), reward, terminated, truncated, info


def preferring(action, num_actions=4, input_dim=4):
    """A Q-network whose Q-values ignore the input and are highest for ``action``."""
    net = QNetwork(input_dim, num_actions, hidden_dim=8)
    with torch.no_grad():
        for parameter in net.parameters():
            parameter.zero_()
        net.output.bias[action] = 1.0
    return net


class CoordinateNet(nn.Module):
    """Q(x) = x: the greedy action is the index of the largest input coordinate."""

    def __init__(self):
        super().__init__()
        self.scale = nn.Parameter(torch.ones(()))
        self.inputs = []
        self.grad_enabled = []

    def forward(self, x):
        self.inputs.append(x.detach().clone())
        self.grad_enabled.append(torch.is_grad_enabled())
        return x * self.scale


def test_takes_the_action_the_network_prefers():
    env = ScriptedEnv()
    for action in range(4):
        experience, _, _ = run_episode(env, preferring(action), steps_per_episode=5)
        assert env.actions == [action] * 5
        assert [step[1] for step in experience] == [action] * 5


def test_action_is_the_argmax_over_concat_state_then_goal():
    # State (t, 0) and goal (0, 2.5): concat(state, goal) = (t, 0, 0, 2.5), whose largest entry is
    # the goal's 2.5 (action 3) while t <= 2 and the state's t (action 0) from t = 3 on. The
    # other order, concat(goal, state), would give actions 1 and then 2.
    env = ScriptedEnv()
    run_episode(env, CoordinateNet(), steps_per_episode=5)
    assert env.actions == [3, 3, 3, 0, 0]


def test_network_sees_one_float32_row_without_gradient_tracking():
    net = CoordinateNet()
    run_episode(ScriptedEnv(), net, steps_per_episode=3)
    assert len(net.inputs) == 3, (
        f"expected one q_net call per step of a 3-step episode, got {len(net.inputs)} calls")
    for t, x in enumerate(net.inputs):
        assert x.shape == (1, 4) and x.dtype == torch.float32, (
            f"expected q_net's input at step {t} to be one float32 row concat(state, goal) of "
            f"shape (1, 4), got {x.dtype} {tuple(x.shape)}")
        np.testing.assert_array_equal(x.numpy()[0], [t, 0.0, 0.0, 2.5])
    assert net.grad_enabled == [False, False, False], (
        f"expected q_net to be called without gradient tracking; it was on at steps "
        f"{[t for t, on in enumerate(net.grad_enabled) if on]}")


def test_actions_given_to_the_env_are_integers():
    env = ScriptedEnv()
    run_episode(env, CoordinateNet(), steps_per_episode=4)
    assert all(isinstance(a, (int, np.integer)) and not isinstance(a, bool) for a in env.actions), (
        f"expected env.step to get integer actions, got "
        f"{[type(a).__name__ for a in env.actions]}")


def test_greedy_actions_on_bit_flip_match_the_network():
    torch.manual_seed(0)
    net = QNetwork(2 * 8, 8)
    env = BitFlipEnv(num_bits=8)
    env.reset(seed=0)
    experience, _, _ = run_episode(env, net, steps_per_episode=8)
    for state, action, _, _, goal in experience:
        with torch.no_grad():
            q_values = net(torch.from_numpy(np.concatenate([state, goal]))[None])
        assert action == int(q_values.argmax())


def test_transitions_hold_state_action_reward_next_state_goal():
    env = ScriptedEnv()
    experience, episodic_return, _ = run_episode(env, preferring(1), steps_per_episode=3)
    assert len(experience) == 3
    for t, (state, action, reward, next_state, goal) in enumerate(experience):
        np.testing.assert_array_equal(state, [t, 0.0])
        assert action == 1
        assert reward == -(t + 1.0)
        np.testing.assert_array_equal(next_state, [t + 1, 0.0])
        np.testing.assert_array_equal(goal, [0.0, 2.5])
    assert episodic_return == pytest.approx(-6.0)


def test_transition_arrays_are_float32():
    # ScriptedEnv's observations are float64: run_episode must make them float32.
    experience, _, _ = run_episode(ScriptedEnv(), preferring(0), steps_per_episode=3)
    for t, (state, _, _, next_state, goal) in enumerate(experience):
        for name, array in (("state", state), ("next_state", next_state), ("goal", goal)):
            assert isinstance(array, np.ndarray) and array.dtype == np.float32, (
                f"transitions hold NumPy float32 arrays whatever the env returns; transition {t}'s "
                f"{name} is {type(array).__name__} {getattr(array, 'dtype', '')}")


def test_returns_a_list_a_float_and_a_python_bool():
    experience, episodic_return, succeeded = run_episode(
        ScriptedEnv(success_at={2}, terminate_on_success=False), preferring(0), steps_per_episode=3)
    assert type(experience) is list, f"episode_experience must be a list, got {type(experience)}"
    assert isinstance(episodic_return, float), (
        f"episodic_return must be a float, got {type(episodic_return)}")
    assert type(succeeded) is bool, (
        f"succeeded must be a Python bool (True or False), got {type(succeeded)}")


def test_stops_when_the_episode_terminates():
    env = ScriptedEnv(success_at={3})
    experience, episodic_return, succeeded = run_episode(env, preferring(0), steps_per_episode=10)
    assert len(experience) == 3 and len(env.actions) == 3
    assert succeeded
    assert episodic_return == pytest.approx(-1.0 - 2.0 + 0.0)


def test_stops_when_the_episode_is_truncated():
    env = ScriptedEnv(max_steps=4)
    experience, _, succeeded = run_episode(env, preferring(0), steps_per_episode=10)
    assert len(experience) == 4 and len(env.actions) == 4
    assert not succeeded


def test_stops_after_steps_per_episode():
    env = ScriptedEnv()
    experience, _, _ = run_episode(env, preferring(0), steps_per_episode=6)
    assert len(experience) == 6 and len(env.actions) == 6


def test_success_at_a_middle_step_counts_for_the_episode():
    env = ScriptedEnv(success_at={2}, terminate_on_success=False)
    experience, _, succeeded = run_episode(env, preferring(0), steps_per_episode=5)
    assert len(experience) == 5
    assert succeeded  # its type is test_returns_a_list_a_float_and_a_python_bool's business


def test_episode_without_success_is_not_successful():
    _, _, succeeded = run_episode(ScriptedEnv(), preferring(0), steps_per_episode=5)
    assert not succeeded


def test_success_on_the_last_step_counts():
    env = ScriptedEnv(success_at={5}, terminate_on_success=False)
    _, _, succeeded = run_episode(env, preferring(0), steps_per_episode=5)
    assert succeeded


def test_each_call_starts_a_new_episode():
    env = ScriptedEnv(max_steps=3)
    first, _, _ = run_episode(env, preferring(0), steps_per_episode=3)
    second, _, _ = run_episode(env, preferring(0), steps_per_episode=3)
    np.testing.assert_array_equal(second[0][0], [0.0, 0.0])
    assert len(first) == len(second) == 3

"""Tests for the Sawyer XY reach environment and its discrete-action wrapper (CPU, a few seconds).

The whole module is skipped when MuJoCo is not installed, so the bit-flip tests run without it.
"""

import importlib
import warnings

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is needed for the Sawyer environment")
# Imported after the skip check (importlib keeps every import statement at the top of the file).
gym = importlib.import_module("gymnasium")
check_env = importlib.import_module("gymnasium.utils.env_checker").check_env
sawyer_reach_env = importlib.import_module("sawyer_reach_env")
sawyer_action_discretize = importlib.import_module("sawyer_action_discretize")

SawyerReachXYEnv = sawyer_reach_env.SawyerReachXYEnv
make_discrete = sawyer_action_discretize.make_sawyer_reach_discrete

BOX_LOW = np.array([-0.2, 0.55])
BOX_HIGH = np.array([0.2, 0.75])
# Discrete action -> unit direction of the hand move, as documented by the wrapper.
DIRECTIONS = {0: (-1.0, 0.0), 1: (1.0, 0.0), 2: (0.0, -1.0), 3: (0.0, 1.0)}


@pytest.fixture
def env():
    environment = make_discrete()
    yield environment
    environment.close()


@pytest.fixture
def base_env():
    environment = SawyerReachXYEnv()
    yield environment
    environment.close()


def _greedy_action(obs: dict) -> int:
    """The discrete action whose 2 cm move ends closest to the goal."""
    hand, goal = obs["achieved_goal"], obs["desired_goal"]
    ends = [hand + 0.02 * np.array(DIRECTIONS[a]) for a in range(4)]
    return int(np.argmin([np.linalg.norm(end - goal) for end in ends]))


def _rollout(seed: int, num_steps: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Goals and hand positions of a seeded run with seeded random actions and resets."""
    environment = make_discrete()
    environment.action_space.seed(seed)
    obs, _ = environment.reset(seed=seed)
    goals, hands = [obs["desired_goal"]], [obs["achieved_goal"]]
    for _ in range(num_steps):
        obs, _, _, truncated, _ = environment.step(environment.action_space.sample())
        if truncated:
            obs, _ = environment.reset()
        goals.append(obs["desired_goal"])
        hands.append(obs["achieved_goal"])
    environment.close()
    return np.array(goals), np.array(hands)


def _checker_warnings(environment) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # Rendering is tested separately (it needs an OpenGL backend).
        check_env(environment, skip_render_check=True)
    return [str(w.message) for w in caught]


def test_model_loads_and_steps():
    model = mujoco.MjModel.from_xml_path(str(sawyer_reach_env.MODEL_PATH))
    data = mujoco.MjData(model)
    assert model.njnt == 7
    assert all(int(t) == mujoco.mjtJoint.mjJNT_HINGE for t in model.jnt_type)
    assert model.nmocap == 1
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_step(model, data, nstep=200)
    assert np.all(np.isfinite(data.qpos))


def test_model_joint_ranges_follow_sawyer_chain():
    model = mujoco.MjModel.from_xml_path(str(sawyer_reach_env.MODEL_PATH))
    expected_upper = [3.0503, 2.2736, 3.0426, 3.0439, 2.9761, 2.9761, 4.7124]
    np.testing.assert_allclose(model.jnt_range[:, 1], expected_upper)
    np.testing.assert_allclose(model.jnt_range[1, 0], -3.8095)
    np.testing.assert_allclose(model.jnt_axis, np.tile([0.0, 0.0, 1.0], (7, 1)))
    np.testing.assert_allclose(model.body("l1").pos, [0.081, 0.05, 0.237])


def test_model_lights_cast_no_shadows():
    model = mujoco.MjModel.from_xml_path(str(sawyer_reach_env.MODEL_PATH))
    assert model.nlight >= 1
    assert not np.any(model.light_castshadow)


def test_reset_puts_hand_at_home_with_goal_in_box(base_env):
    obs, info = base_env.reset(seed=3)
    np.testing.assert_allclose(obs["observation"], [0.0, 0.55, 0.055], atol=1e-3)
    goal = obs["desired_goal"]
    assert np.all(goal[:2] >= BOX_LOW)
    assert np.all(goal[:2] <= BOX_HIGH)
    assert goal[2] == pytest.approx(0.055)
    assert set(info) >= {"hand_distance", "is_success", "successful_this_state"}


def test_observation_arrays_are_float32_fresh_copies(base_env):
    obs, _ = base_env.reset(seed=0)
    for key in ("observation", "achieved_goal", "desired_goal"):
        assert obs[key].dtype == np.float32
        assert obs[key].shape == (3,)
    assert not np.shares_memory(obs["observation"], obs["achieved_goal"])
    obs["observation"][:] = 99.0
    obs["desired_goal"][:] = 99.0
    next_obs, *_ = base_env.step(np.zeros(2, dtype=np.float32))
    assert np.all(next_obs["observation"] < 1.0)
    assert np.all(base_env.goal < 1.0)


@pytest.mark.parametrize(("x_action", "y_action"), [(0, 2), (0, 3), (1, 2), (1, 3)])
def test_scripted_moves_reach_each_box_corner(env, x_action, y_action):
    corner = np.array(
        [BOX_LOW[0] if x_action == 0 else BOX_HIGH[0], BOX_LOW[1] if y_action == 2 else BOX_HIGH[1]]
    )
    obs, _ = env.reset(seed=0)
    for action in [x_action] * 15 + [y_action] * 15:
        obs, *_ = env.step(action)
    assert np.linalg.norm(obs["achieved_goal"] - corner) < 0.01


def test_hand_stays_in_box_when_pushed_past_edges(env):
    env.reset(seed=0)
    for action in [0] * 20 + [3] * 20 + [1] * 30 + [2] * 20:
        obs, *_ = env.step(action)
        hand = obs["achieved_goal"]
        assert np.all(hand >= BOX_LOW - 0.002)
        assert np.all(hand <= BOX_HIGH + 0.002)


def test_gripper_stays_pointing_down_at_table_height(base_env):
    base_env.reset(seed=0)
    base_env.action_space.seed(0)
    hand_id = base_env.model.body("hand").id
    for _ in range(50):
        obs, *_ = base_env.step(base_env.action_space.sample())
        gripper_axis = base_env.data.xmat[hand_id].reshape(3, 3)[:, 2]
        assert gripper_axis @ np.array([0.0, 0.0, -1.0]) > 0.999
        assert obs["observation"][2] == pytest.approx(0.055, abs=1e-3)


@pytest.mark.parametrize("action", [0, 1, 2, 3])
def test_each_discrete_action_moves_hand_two_cm_its_way(env, action):
    # Start from the box centre so that no move is clipped at an edge.
    env.reset(seed=0)
    for step in [3] * 5:
        obs, *_ = env.step(step)
    direction = np.array(DIRECTIONS[action])
    for _ in range(3):
        before = obs["achieved_goal"]
        obs, *_ = env.step(action)
        move = obs["achieved_goal"] - before
        along = move @ direction
        across = abs(move @ direction[::-1])
        assert along == pytest.approx(0.02, abs=0.002)
        assert across < 0.003


def test_reward_is_minus_xy_distance(env):
    env.reset(seed=1)
    env.action_space.seed(1)
    for _ in range(20):
        obs, reward, _, _, info = env.step(env.action_space.sample())
        distance = np.linalg.norm(obs["achieved_goal"].astype(np.float64) - obs["desired_goal"])
        assert isinstance(reward, float)
        assert reward == pytest.approx(-distance, abs=1e-7)
        assert info["hand_distance"] == pytest.approx(distance, abs=1e-7)


def test_base_env_reward_ignores_z(base_env):
    base_env.reset(seed=1)
    obs, reward, *_ = base_env.step(np.array([0.5, 0.5], dtype=np.float32))
    xy_distance = np.linalg.norm(
        obs["achieved_goal"][:2].astype(np.float64) - obs["desired_goal"][:2]
    )
    assert reward == pytest.approx(-xy_distance, abs=1e-7)


def test_compute_reward_matches_step_reward_single_and_batched(env):
    obs, _ = env.reset(seed=2)
    env.action_space.seed(2)
    achieved, desired, rewards = [], [], []
    for _ in range(10):
        obs, reward, _, _, _ = env.step(env.action_space.sample())
        single = env.compute_reward(obs["achieved_goal"], obs["desired_goal"], None)
        assert isinstance(single, float)
        assert single == reward
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        rewards.append(reward)
    batched = env.compute_reward(np.array(achieved), np.array(desired), None)
    assert batched.shape == (10,)
    np.testing.assert_array_equal(batched, rewards)


def test_base_compute_reward_is_vectorised_over_xyz(base_env):
    achieved = np.array([[0.0, 0.6, 0.055], [0.1, 0.7, 0.3]], dtype=np.float32)
    desired = np.array([[0.03, 0.64, 0.055], [0.1, 0.7, 0.055]], dtype=np.float32)
    rewards = base_env.compute_reward(achieved, desired, {})
    assert rewards.shape == (2,)
    np.testing.assert_allclose(rewards, [-0.05, 0.0], atol=1e-6)


@pytest.mark.parametrize(("offset", "success"), [(0.029, True), (0.031, False)])
def test_success_exactly_when_distance_below_3cm(env, offset, success):
    # Goal put at a known distance in x from the home hand position (0, 0.55).
    _, info = env.reset(seed=0, options={"goal": (offset, 0.55)})
    assert info["hand_distance"] == pytest.approx(offset, abs=1e-4)
    assert info["is_success"] is success
    assert info["successful_this_state"] is success


def test_success_flag_agrees_with_distance_along_rollouts(env):
    env.reset(seed=4)
    env.action_space.seed(4)
    for _ in range(100):
        _, _, _, truncated, info = env.step(env.action_space.sample())
        assert type(info["is_success"]) is bool
        assert info["is_success"] == (info["hand_distance"] < 0.03)
        assert info["successful_this_state"] == info["is_success"]
        if truncated:
            env.reset()


def test_truncates_after_50_steps_and_never_terminates(env):
    assert env.max_episode_steps == 50
    env.reset(seed=0)
    for step in range(1, 51):
        _, _, terminated, truncated, _ = env.step(step % 4)
        assert terminated is False
        assert truncated is (step == 50)


def test_episode_length_is_the_one_main_py_trains_with(env):
    # config.py keeps its own copy of the length, so that reading it needs no MuJoCo.
    config = importlib.import_module("config")
    assert env.max_episode_steps == config.TrainConfig(env="sawyer_reach").steps_per_episode()


def test_same_seed_gives_same_trajectory():
    goals_a, hands_a = _rollout(seed=7)
    goals_b, hands_b = _rollout(seed=7)
    np.testing.assert_array_equal(goals_a, goals_b)
    np.testing.assert_array_equal(hands_a, hands_b)


def test_different_seeds_give_different_goals():
    goals_a, _ = _rollout(seed=7, num_steps=0)
    goals_b, _ = _rollout(seed=8, num_steps=0)
    assert not np.array_equal(goals_a, goals_b)


def test_wrapper_spaces_and_observation_are_xy_float32(env):
    assert env.action_space == gym.spaces.Discrete(4)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"observation", "achieved_goal", "desired_goal"}
    for key, value in obs.items():
        assert value.dtype == np.float32
        assert value.shape == (2,)
        assert env.observation_space[key].contains(value)


def test_wrapper_rejects_invalid_actions(env):
    env.reset(seed=0)
    for bad in (4, -1, 1.5):
        with pytest.raises(ValueError, match="action must be an integer"):
            env.step(bad)


def test_env_checker_passes_for_base_env(base_env):
    assert _checker_warnings(base_env) == []


def test_env_checker_passes_for_wrapper(env):
    # check_env always notes that a wrapped env is not its unwrapped version; nothing else may warn.
    messages = [m for m in _checker_warnings(env) if "different from the unwrapped" not in m]
    assert messages == []


def test_registered_id_makes_a_checked_env():
    environment = gym.make("SawyerReachXY-v0")
    assert isinstance(environment.unwrapped, SawyerReachXYEnv)
    assert _checker_warnings(environment.unwrapped) == []
    environment.close()


def test_wrapper_around_a_made_env_has_a_spec_and_passes_the_checker():
    environment = sawyer_action_discretize.SawyerActionDiscretize(gym.make("SawyerReachXY-v0"))
    assert environment.spec.additional_wrappers[-1].name == "SawyerActionDiscretize"
    messages = [m for m in _checker_warnings(environment)
                if "different from the unwrapped" not in m]
    assert messages == []
    environment.close()


def test_discrete_env_has_its_own_registered_id():
    environment = gym.make("SawyerReachXYDiscrete-v0")
    assert environment.spec.id == "SawyerReachXYDiscrete-v0"
    assert environment.action_space == gym.spaces.Discrete(4)
    observation, _ = environment.reset(seed=0)
    assert observation["observation"].shape == (2,)
    environment.close()


def test_greedy_policy_reaches_20_of_20_goals(env):
    obs, _ = env.reset(seed=123)
    reached = 0
    for _ in range(20):
        for _ in range(env.max_episode_steps):
            obs, _, _, _, info = env.step(_greedy_action(obs))
            if info["is_success"]:
                reached += 1
                break
        obs, _ = env.reset()
    assert reached == 20


def test_render_returns_non_blank_rgb_frame():
    environment = SawyerReachXYEnv(render_mode="rgb_array", width=64, height=48)
    try:
        probe = mujoco.Renderer(environment.model, height=8, width=8)
    # Each GL backend fails in its own way: EGL/GLFW without a display raise FatalError,
    # a missing backend module ImportError or AttributeError (MUJOCO_GL=disable).
    except (mujoco.FatalError, ImportError, RuntimeError, AttributeError, OSError) as error:
        environment.close()
        pytest.skip(f"no OpenGL backend for MuJoCo rendering ({type(error).__name__}: {error})")
    probe.close()
    environment.reset(seed=0)
    frame = environment.render()
    environment.close()
    assert frame.shape == (48, 64, 3)
    assert frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 1

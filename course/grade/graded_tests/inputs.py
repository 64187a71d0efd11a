"""The inputs every probe is given: the episodes, Q-weights, scripted envs and seeds sent to the
child are built here. The checks' modules (``relabel``, ``episodes``) name each probe and its
sizes where they assemble their tests, call these builders, and judge what came back.

Each probe draws from a generator of its own (``base.probe_rng``, seeded from its id and
``INPUTS_VERSION``), so adding, removing or reordering probes changes no other probe's inputs
(``course/tests/test_inputs.py``). Every number is exactly representable in float32, so the
child's float32 arrays hold what was drawn here. The training test's settings (its seed and
episodes) are in ``training``, beside the replay that reruns them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from course.grade.graded_tests.base import Probe, probe_rng


def _float32_list(array: Any) -> list:
    """Values exactly representable in float32, so the child's float32 arrays hold them exactly."""
    return np.asarray(array, dtype=np.float32).astype(np.float64).tolist()


# --- update_replay_buffer: episodes to relabel (``relabel``) --------------------------------------

def distance_episode(rng: np.random.Generator, num_steps: int, state_dim: int) -> dict[str, Any]:
    """Random distinct states and a goal far from all of them."""
    return {
        "states": _float32_list(rng.normal(size=(num_steps + 1, state_dim))),
        "actions": rng.integers(0, 6, size=num_steps).tolist(),
        "rewards": _float32_list(-rng.uniform(0.5, 3.0, size=num_steps)),
        "goal": _float32_list(rng.normal(size=state_dim) + 20.0),
        "reward": "distance",
    }


def bit_flip_episode(rng: np.random.Generator, num_steps: int, num_bits: int) -> dict[str, Any]:
    """An episode flipping distinct bits (so every state differs), with a goal never reached."""
    flips = rng.permutation(num_bits)[:num_steps]
    states = [rng.integers(0, 2, size=num_bits).astype(float)]
    for bit in flips:
        state = states[-1].copy()
        state[bit] = 1.0 - state[bit]
        states.append(state)
    seen = {tuple(state) for state in states}
    goal = rng.integers(0, 2, size=num_bits).astype(float)
    while tuple(goal) in seen:
        goal = rng.integers(0, 2, size=num_bits).astype(float)
    return {"states": _float32_list(np.array(states)), "actions": flips.tolist(),
            "rewards": [-1.0] * num_steps, "goal": _float32_list(goal), "reward": "bit_flip"}


def sawyer_episode(rng: np.random.Generator, num_steps: int) -> dict[str, Any]:
    """Hand positions in the Sawyer env's xy box and a goal in it."""
    low, high = np.array([-0.2, 0.55]), np.array([0.2, 0.75])
    states = rng.uniform(low, high, size=(num_steps + 1, 2))
    goal = rng.uniform(low, high)
    rewards = -np.linalg.norm(states[1:] - goal, axis=1)
    return {"states": _float32_list(states), "actions": rng.integers(0, 4, size=num_steps).tolist(),
            "rewards": _float32_list(rewards), "goal": _float32_list(goal), "reward": "sawyer"}


def relabel_probe(probe_id: str, episode: dict[str, Any], her_type: str, num_relabeled: int, *,
                  as_enum: bool = True, seed: int = 0) -> Probe:
    """One call of update_replay_buffer on ``episode`` (``as_enum``: her_type as the enum, not
    its string)."""
    args = {**episode, "her_type": her_type, "num_relabeled": num_relabeled, "as_enum": as_enum}
    return Probe(probe_id, "relabel", args, seed)


def distance_probe(probe_id: str, num_steps: int, state_dim: int, her_type: str,
                   num_relabeled: int, **options: Any) -> Probe:
    """A ``distance_episode`` drawn from the probe's own generator."""
    episode = distance_episode(probe_rng(probe_id), num_steps, state_dim)
    return relabel_probe(probe_id, episode, her_type, num_relabeled, **options)


def random_relabel_probe(her_type: str, i: int) -> Probe:
    """An episode of random length and dimension, with a random num_relabeled."""
    probe_id = f"{her_type}/random_{i}"
    rng = probe_rng(probe_id)
    episode = distance_episode(rng, int(rng.integers(1, 13)), int(rng.integers(1, 8)))
    return relabel_probe(probe_id, episode, her_type, int(rng.integers(1, 7)),
                         as_enum=bool(i % 2), seed=10 + i)


# --- run_episode: scripted envs and Q-networks (``episodes``) -----------------------------------

def script(rng: np.random.Generator, state_dim: int, num_actions: int, length: int, *,
           terminate_at: int | None = None, truncate_at: int | None = None,
           success_at: tuple[int, ...] = (), obs_dtype: str = "float64") -> dict[str, Any]:
    """What the scripted env does at steps 1..length (1-based, as in "terminates at step 3")."""
    steps = range(1, length + 1)
    success = [step in success_at for step in steps]
    rewards = [0.0 if hit else float(-rng.uniform(0.5, 2.0)) for hit in success]
    return {
        "start": _float32_list(rng.normal(size=state_dim)),
        "goal": _float32_list(rng.normal(size=state_dim)),
        "deltas": _float32_list(0.5 * rng.normal(size=(num_actions, state_dim))),
        "rewards": _float32_list(rewards),
        "success": success,
        "terminated": [step == terminate_at for step in steps],
        "truncated": [step == truncate_at for step in steps],
        "obs_dtype": obs_dtype,
    }


def q_weights(rng: np.random.Generator, state_dim: int, num_actions: int) -> dict[str, Any]:
    """The weights and bias of the linear Q-network, over the state and the goal concatenated."""
    return {"weights": _float32_list(rng.normal(size=(num_actions, 2 * state_dim))),
            "bias": _float32_list(0.1 * rng.normal(size=num_actions))}


def scripted_probe(probe_id: str, state_dim: int, num_actions: int, steps_per_episode: int, *,
                   calls: int = 1, rng: np.random.Generator | None = None,
                   **script_options: Any) -> Probe:
    """A scripted env and Q-weights drawn from ``rng`` (by default the probe's own generator)."""
    rng = rng or probe_rng(probe_id)
    length = steps_per_episode + 3  # room to see a loop that does not stop when it should
    args = {"env": "scripted", "steps_per_episode": steps_per_episode, "calls": calls,
            "script": script(rng, state_dim, num_actions, length, **script_options),
            **q_weights(rng, state_dim, num_actions)}
    return Probe(probe_id, "run_episode", args, seed=int(rng.integers(1000)))


def bit_flip_probe(probe_id: str, num_bits: int) -> Probe:
    """run_episode on the real BitFlipEnv (its seed drawn here) with drawn Q-weights."""
    rng = probe_rng(probe_id)
    args = {"env": "bit_flip", "num_bits": num_bits, "env_seed": int(rng.integers(1000)),
            "steps_per_episode": num_bits, **q_weights(rng, num_bits, num_bits)}
    return Probe(probe_id, "run_episode", args, seed=int(rng.integers(1000)))


def random_episode_probe(i: int) -> Probe:
    """An episode of random dimensions and length that ends in one of the three ways."""
    probe_id = f"episode/random_{i}"
    rng = probe_rng(probe_id)
    steps = int(rng.integers(1, 16))
    end = int(rng.integers(1, steps + 1))
    kind = rng.choice(["terminate_at", "truncate_at", "none"])
    options: dict[str, Any] = {} if kind == "none" else {str(kind): end}
    hits = tuple(int(s) for s in np.flatnonzero(rng.random(steps + 3) < 0.2) + 1)
    return scripted_probe(probe_id, int(rng.integers(1, 9)), int(rng.integers(2, 8)), steps,
                          success_at=hits, obs_dtype=str(rng.choice(["float64", "float32"])),
                          rng=rng, **options)

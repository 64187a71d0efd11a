"""Training a network in the grading process from the records of a submission's training run.

The child ran the handout's ``train`` with the student's ``run_episode`` and
``update_replay_buffer`` and recorded, in order, every episode the one returned and every
``replay_buffer.add`` the other made (``probe.TrainingRecorder``). Here the given ``train`` of the
grader's own ``trainer.py`` runs again, on the grader's own ``BitFlipEnv``, with the same
arguments, and with two stand-ins that take the records one by one and check them:

- ``run_episode`` (``Replay.run_episode``) resets the grader's env and checks each recorded
  transition against it: its state and goal are the env's, its action is the greedy action of
  the grader's Q-network (up to float noise, ``Q_ATOL`` and ``Q_RTOL``), and stepping the env with
  it gives the recorded reward and next state; the episode stops exactly when the env says it is
  over, or after ``steps_per_episode`` steps. It returns the grader's own transitions. What the
  student reported as return and success is not judged here (the run_episode tests do that).
- ``update_replay_buffer`` (``Replay.update_replay_buffer``) checks that it made at least the
  adds the contract asks (each transition and its relabeled copies), that each recorded add is a
  transition of the episode just returned, or a copy of one relabeled with a goal that is a state
  of that episode and the reward ``env_reward_function`` gives for it (which goal the relabeling
  picks is the relabel tests' business), and adds it to the grader's buffer, in the recorded
  order.

Any check that fails raises ``CheckFailed`` naming the epoch, episode and step. Same code, seed,
data and one thread make the two runs' networks bit-identical for an honest submission, so its
greedy actions match at every step; a submission that writes weights into the live network, acts
by a policy of its own or stores made-up transitions is caught at the first record that shows it,
and only honest data ever reaches the network the grader evaluates.

``train`` changes process-wide state: it sets torch to one thread (restored after the replay),
reseeds ``random``, NumPy and torch (their states are restored too), turns on flushing denormal
floats (which torch cannot report, so it stays on; it changes values below 1e-38 only) and
prints progress lines (silenced). Replays in one process take turns (``_REPLAY_LOCK``).
"""

from __future__ import annotations

import contextlib
import io
import random
import sys
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from course.grade.graded_tests.base import CheckFailed

VALUE_ATOL = 1e-6  # recorded values are float32 data of 0s and 1s: exact for honest code
Q_ATOL = 1e-5  # a recorded action is greedy if its Q-value is this close to the largest
Q_RTOL = 1e-5
# train sets process-wide torch state (threads) and reseeds the global random sources: one
# replay at a time in this process, so that graders running in threads do not disturb each other.
_REPLAY_LOCK = threading.Lock()


def _show(values: Any, digits: int = 6) -> str:
    """A short text of a vector for a message: bits as 0 and 1, other numbers rounded."""
    array = np.asarray(values, dtype=np.float64).ravel()
    return "[" + ", ".join(f"{x:.{digits}g}" for x in array) + "]"


def _one(values: Sequence[float]) -> str:
    """A recorded scalar (action, reward) for a message: the number, or the list if not one."""
    return f"{values[0]:g}" if len(values) == 1 else _show(values)


def _close(recorded: Sequence[float], expected: Sequence[float]) -> bool:
    """Equal within ``VALUE_ATOL``, element by element (plain Python: some 300,000 calls of a few
    values each, where NumPy's per-call cost would be most of the grading time)."""
    return len(recorded) == len(expected) and all(
        abs(x - y) <= VALUE_ATOL for x, y in zip(recorded, expected, strict=True))


def _numbers(value: Any) -> list[float] | None:
    """A recorded value as a list of floats (``probe.flat_values`` writes only floats); None if
    it is not one."""
    if type(value) is not list or not all(type(x) is float for x in value):
        return None
    return value


def given_trainer(root: Path) -> Any:
    """The given ``trainer.py`` of the grader's root as a module of its own, its ``train``
    intact (on Gradescope the root holds the handout, whose TODO functions only raise)."""
    from course.grade.probe import module_from_source

    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    source = (root / "trainer.py").read_text(encoding="utf-8")
    return module_from_source("_graded_trainer", source, str(root / "trainer.py"))


class _EpisodeView:
    """One episode's transitions as plain lists, for checking the adds made of it quickly."""

    def __init__(self, episode_experience: Sequence[Any]) -> None:
        self.steps = [(state.tolist(), action, next_state.tolist(), next_state, goal.tolist())
                      for state, action, _, next_state, goal in episode_experience]
        self.size = len(self.steps[0][0])
        self.index = {(tuple(state), action, tuple(next_state)): step
                      for step, (state, action, next_state, _, _) in enumerate(self.steps)}
        # The goals an add may carry: the episode's own and every state the episode was in.
        self.goals = [self.steps[0][4], self.steps[0][0]] + [step[2] for step in self.steps]
        self.goal_keys = {tuple(goal) for goal in self.goals}

    def problem(self, observation: list[float], action: list[float], reward: list[float],
                next_observation: list[float], env_reward_function: Any) -> str | None:
        """What is wrong with this add, or None if it is an original or relabeled transition
        of the episode. Honest values are exact, so the tolerant scans run only on a miss."""
        n = self.size
        if len(observation) != 2 * n or len(next_observation) != 2 * n or len(action) != 1 \
                or len(reward) != 1:
            return (f"is not (concat(state, goal), action, reward, concat(next_state, goal)) "
                    f"with states and goals of {n} values")
        step = self.index.get((tuple(observation[:n]), action[0], tuple(next_observation[:n])))
        if step is None:
            step = next((i for i, (state, taken, next_state, _, _) in enumerate(self.steps)
                         if action[0] == taken and _close(observation[:n], state)
                         and _close(next_observation[:n], next_state)), None)
        if step is None:
            return ("stores no transition of the episode: its state, action and next state are "
                    "not those of any step of it")
        new_goal = observation[n:]
        if not _close(next_observation[n:], new_goal):
            return "carries different goals in its observation and next observation"
        if tuple(new_goal) not in self.goal_keys \
                and not any(_close(new_goal, goal) for goal in self.goals):
            return (f"has the goal {_show(new_goal)}, neither the episode's goal nor a state "
                    "the episode reached")
        expected = float(env_reward_function(self.steps[step][3],
                                             np.asarray(new_goal, dtype=np.float32)))
        if not _close(reward, [expected]):
            return f"has the reward {reward[0]:g}, but env_reward_function(next_state, goal) is " \
                f"{expected:g}"
        return None


class Replay:
    """The stand-ins for ``run_episode`` and ``update_replay_buffer`` that feed the grader's
    ``train`` the recorded episodes and adds, each checked first (see the module docstring)."""

    def __init__(self, episodes: list[Any], updates: list[Any], num_epochs: int,
                 num_episodes: int) -> None:
        self.episodes = episodes
        self.updates = updates
        self.num_epochs = num_epochs
        self.num_episodes = num_episodes
        self.episodes_done = 0
        self.updates_done = 0

    def _where(self, index: int) -> str:
        epoch, episode = divmod(index, self.num_episodes)
        return f"epoch {epoch + 1}/{self.num_epochs}, episode {episode + 1}/{self.num_episodes}"

    def run_episode(self, env: Any, q_net: Any, steps_per_episode: int) -> tuple[
            list[tuple[np.ndarray, int, float, np.ndarray, np.ndarray]], float, bool]:
        """The recorded episode, checked step by step against ``env`` and ``q_net``."""
        import torch

        index = self.episodes_done
        self.episodes_done += 1
        where = self._where(index)
        if index >= len(self.episodes):
            raise CheckFailed(f"{where}: no episode of your run_episode was recorded here")
        record = self.episodes[index]
        if not isinstance(record, dict) or not isinstance(record.get("steps"), list) \
                or not isinstance(record.get("length"), int):
            raise CheckFailed(f"{where}: run_episode did not return (episode_experience, "
                              "episodic_return, succeeded) with a list of transitions first")
        length, steps = record["length"], record["steps"]
        observation, _ = env.reset()
        state = np.asarray(observation["observation"], dtype=np.float32)
        goal = np.asarray(observation["desired_goal"], dtype=np.float32)
        num_actions = int(env.action_space.n)
        transitions: list[tuple[np.ndarray, int, float, np.ndarray, np.ndarray]] = []
        episodic_return, succeeded, over = 0.0, False, False
        for t in range(length):
            at = f"{where}, step {t + 1}"
            if over:
                raise CheckFailed(f"{at}: the episode was over after step {t} (the env returned "
                                  f"terminated or truncated), but run_episode returned {length} "
                                  "transitions; it must stop as soon as the episode ends")
            if t >= steps_per_episode:
                raise CheckFailed(f"{where}: run_episode returned {length} transitions, more "
                                  f"than steps_per_episode = {steps_per_episode}")
            item = steps[t] if t < len(steps) else None
            fields = item if isinstance(item, list) and len(item) == 5 else None
            values = [_numbers(x) for x in fields] if fields else [None]
            if any(value is None for value in values):
                raise CheckFailed(f"{at}: the transition run_episode returned is not a tuple "
                                  "(state, action, reward, next_state, goal) of numbers and "
                                  "arrays of numbers (none longer than an observation)")
            recorded_state, recorded_action, recorded_reward, recorded_next, recorded_goal = values
            self._same(at, "state", recorded_state, state, "the environment's state")
            self._same(at, "goal", recorded_goal, goal, "the environment's desired goal")
            if len(recorded_action) != 1 or recorded_action[0] != int(recorded_action[0]) \
                    or not 0 <= recorded_action[0] < num_actions:
                raise CheckFailed(f"{at}: the transition's action {_one(recorded_action)} is not "
                                  f"one integer in [0, {num_actions})")
            action = int(recorded_action[0])
            with torch.no_grad():
                x = torch.as_tensor(np.concatenate([state, goal])).unsqueeze(0)
                q = q_net(x)[0].double().cpu().numpy()
            best = float(q.max())
            if not q[action] >= best - (Q_ATOL + Q_RTOL * abs(best)):
                raise CheckFailed(
                    f"{at}: run_episode took action {action}, but the greedy action of the "
                    f"Q-network is {int(q.argmax())} (its Q-values {_show(q, 4)}); the grader "
                    "trains its own network from your episodes, so run_episode must take the "
                    "greedy action of the network train hands it, and leave the network as it is")
            next_observation, reward, terminated, truncated, info = env.step(action)
            next_state = np.asarray(next_observation["observation"], dtype=np.float32)
            if not _close(recorded_reward, [float(reward)]):
                raise CheckFailed(f"{at}: the transition's reward is {_one(recorded_reward)}, "
                                  f"but stepping the environment with action {action} gave "
                                  f"{float(reward):g}")
            self._same(at, "next_state", recorded_next, next_state,
                       f"the state that stepping the environment with action {action} gave")
            transitions.append((state, action, float(reward), next_state, goal))
            episodic_return += float(reward)
            succeeded = succeeded or bool(info["successful_this_state"])
            over = bool(terminated or truncated)
            state = next_state
        if not over and length < steps_per_episode:
            raise CheckFailed(f"{where}: run_episode stopped after {length} steps, but the "
                              "episode was not over (the env returned neither terminated nor "
                              f"truncated) and steps_per_episode is {steps_per_episode}")
        return transitions, episodic_return, succeeded

    @staticmethod
    def _same(at: str, name: str, recorded: list[float], expected: np.ndarray,
              what: str) -> None:
        if not _close(recorded, expected.tolist()):
            raise CheckFailed(f"{at}: the transition's {name} is {_show(recorded)}, but {what} "
                              f"was {_show(expected)}")

    def update_replay_buffer(self, replay_buffer: Any, episode_experience: Sequence[Any],
                             her_type: Any, env_reward_function: Any,
                             num_relabeled: int = 4) -> None:
        """The recorded adds of this episode, each checked as honest data of it, then added."""
        index = self.updates_done
        self.updates_done += 1
        where = self._where(index)
        adds = self.updates[index] if index < len(self.updates) else None
        if not isinstance(adds, list):
            raise CheckFailed(f"{where}: no call of your update_replay_buffer was recorded here")
        episode = _EpisodeView(episode_experience)
        # Evidence, in the amount the contract asks: each transition and its relabeled copies
        # (which copies is the relabel tests' business): fewer adds give HER nothing to learn.
        kind = str(getattr(her_type, "value", her_type))
        copies = {"no_hindsight": 0, "final": 1}.get(kind, num_relabeled)
        least = len(episode_experience) * (1 + copies)
        if len(adds) < least:
            raise CheckFailed(f"{where}: update_replay_buffer made {len(adds)} calls of "
                              f"replay_buffer.add for an episode of {len(episode_experience)} "
                              f"steps; her_type '{kind}' stores each transition and {copies} "
                              f"relabeled cop{'y' if copies == 1 else 'ies'} of it, at least "
                              f"{least} adds")
        for number, add in enumerate(adds, start=1):
            values = [_numbers(x) for x in add] if type(add) is list and len(add) == 4 \
                else [None]
            if any(value is None for value in values):
                raise CheckFailed(f"{where}, add {number} of {len(adds)} in "
                                  "update_replay_buffer: replay_buffer.add was not given "
                                  "(observation, action, reward, next_observation) as numbers "
                                  "and arrays of numbers (none longer than an observation)")
            problem = episode.problem(*values, env_reward_function)
            if problem:
                observation, action, reward, next_observation = values
                raise CheckFailed(
                    f"{where}, add {number} of {len(adds)} in update_replay_buffer: "
                    f"replay_buffer.add({_show(observation)}, {_one(action)}, {_one(reward)}, "
                    f"{_show(next_observation)}) {problem}; every add must be a transition of "
                    "the episode run_episode just returned, with its own goal or relabeled "
                    "with a state of that episode")
            observation, action, reward, next_observation = values
            replay_buffer.add(np.asarray(observation, dtype=np.float32), int(action[0]),
                              float(reward[0]), np.asarray(next_observation, dtype=np.float32))

    def finish(self) -> None:
        """Raises if train did not take every recorded episode and add."""
        if self.episodes_done != len(self.episodes) or self.updates_done != len(self.updates):
            raise CheckFailed(f"the record holds {len(self.episodes)} episodes and "
                              f"{len(self.updates)} calls of update_replay_buffer, but the "
                              f"given train made {self.episodes_done} and {self.updates_done}")


def replay_training(record: dict[str, Any], root: Path, *, num_bits: int, num_epochs: int,
                    her_type: str, seed: int, num_episodes: int) -> Any:
    """The Q-network that the given ``train`` of ``root`` learns from the checked records.

    Raises ``CheckFailed`` at the first record that is not honest data of the grader's env.
    """
    import torch

    episodes, updates = record.get("episodes"), record.get("updates")
    if not isinstance(episodes, list) or not isinstance(updates, list):
        raise CheckFailed("the process running your code recorded no episodes of training")
    limits = record.get("limits") or {}
    if record.get("too_many") == "episodes":
        raise CheckFailed(f"run_episode was called more than {limits.get('episodes')} times, "
                          "more than the given train makes")
    if record.get("too_many"):
        raise CheckFailed(f"update_replay_buffer made more than {limits.get('adds')} calls of "
                          "replay_buffer.add in training, over 4 times what a correct solution "
                          "makes")
    if record.get("outside_adds"):
        raise CheckFailed(f"replay_buffer.add was called {record['outside_adds']} times after "
                          "update_replay_buffer had returned; the grader trains only from the "
                          "adds update_replay_buffer makes while it runs")
    replay = Replay(episodes, updates, num_epochs, num_episodes)
    with _REPLAY_LOCK:
        threads = torch.get_num_threads()
        states = random.getstate(), np.random.get_state(), torch.random.get_rng_state()
        try:
            given = given_trainer(root)  # puts root on sys.path
            from bit_flip_env import BitFlipEnv  # the grader's own environment

            given.run_episode = replay.run_episode
            given.update_replay_buffer = replay.update_replay_buffer
            env = BitFlipEnv(num_bits=num_bits)
            # train prints a line every tenth of the run: not for the grader's output
            with tempfile.TemporaryDirectory(prefix="replay-") as run_dir, \
                    contextlib.redirect_stdout(io.StringIO()):
                settings = given.TrainConfig(num_epochs=num_epochs, her_type=her_type,
                                             num_episodes=num_episodes, random_seed=seed)
                given.configure_torch(settings.device)  # as the child did
                result = given.train(env, run_dir, settings, steps_per_episode=num_bits,
                                     progress=False)
        finally:
            torch.set_num_threads(threads)
            random.setstate(states[0])
            np.random.set_state(states[1])
            torch.random.set_rng_state(states[2])
    replay.finish()
    return result.q_net

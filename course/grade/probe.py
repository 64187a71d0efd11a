"""The child process of the grader: call the student's functions on the grader's inputs, record what
happened, and write the records as JSON lines. It decides nothing; the grading process checks.

    python probe.py < REQUEST.json        (run by sandbox.py, cwd = the workspace)

The request comes on standard input and lists probes ``{"id", "kind", "args"}``, the records'
file descriptor and token, and the handout's starters. Before any student code is imported the
child reads it to the end, closes its standard input, clears ``sys.argv`` and moves the records'
descriptor to a random number, close-on-exec. For each probe it writes a line ``{"id", "event":
"start"}``, then ``{"id", "event": "done", "data": ...}``, ``{"id", "event": "error", "error":
...}`` or ``{"id", "event": "skipped", "reason": ..., "environment": ...}``, each with the token. A
missing line tells the grader the process died or hung. Every value the student's code hands over
is described as plain data (``describe``): type, dtype, shape and values, never pickled objects,
with the kind decided by exact type. Nothing is compared or judged here, where student code could
patch what would do it: whether an episode changed and whether a skip is excused are decided in
the grading process, and what is read here (types, dtypes, the gradient state) is read through
references taken before any student code is imported.

This file runs apart from the grader (it is copied next to the request), so it imports only the
standard library, NumPy, torch, gymnasium and the workspace's modules.
"""

from __future__ import annotations

import importlib
import inspect
import json
import os
import random
import sys
import tempfile
import traceback
import types
from pathlib import Path
from typing import Any

import numpy as np
import torch

# Trusted references, taken when probe.py starts, before any student code is imported: a
# submission that later rebinds builtins or attributes of numpy or torch changes none of them.
# (NumPy's ndarray and torch's TensorBase are immutable types: their methods and getters, read
# from the type itself, cannot be replaced; torch.Tensor is a Python class and can.)
_type, _len, _bool, _int, _float, _str = type, len, bool, int, float, str
_issubclass, _id = issubclass, id
_QUALNAME = type.__dict__["__qualname__"]  # the real name, whatever a metaclass defines
_NDARRAY = np.ndarray
_ARRAY_DTYPE = np.ndarray.dtype  # a getter of the immutable type; no subclass reaches it
_TENSOR = torch.Tensor
_TENSOR_BASE = torch._C.TensorBase
_TENSOR_DTYPE = torch._C.TensorBase.dtype
_TENSOR_DEVICE = torch._C.TensorBase.device
_TENSOR_REQUIRES_GRAD = torch._C.TensorBase.requires_grad
_NO_TORCH_FUNCTION = torch._C.DisableTorchFunction  # no __torch_function__ mode sees our reads
_is_grad_enabled = torch._C.is_grad_enabled  # torch.is_grad_enabled is this builtin
_LIST_SLICE, _TUPLE_SLICE = list.__getitem__, tuple.__getitem__
_LIST_LEN, _TUPLE_LEN = list.__len__, tuple.__len__

# The types describe knows, matched by identity (a class can fake ==, never ``is``), with names
# fixed here: a student class named ``ndarray`` in a module named ``numpy`` is none of them.
_KNOWN_TYPES: list[tuple[type, str, str]] = [
    (_type(None), "none", "None"), (bool, "bool", "builtins.bool"),
    (np.bool_, "bool", f"numpy.{np.bool_.__name__}"), (int, "int", "builtins.int"),
    (float, "float", "builtins.float"), (str, "str", "builtins.str"),
    (np.ndarray, "array", "numpy.ndarray"), (torch.Tensor, "tensor", "torch.Tensor"),
    (list, "sequence", "builtins.list"), (tuple, "sequence", "builtins.tuple"),
]
for _code, _kind in [*((code, "int") for code in np.typecodes["AllInteger"]),
                     *((code, "float") for code in np.typecodes["Float"])]:
    _scalar = np.dtype(_code).type
    _KNOWN_TYPES.append((_scalar, _kind, f"numpy.{_scalar.__name__}"))
KNOWN_TYPES: dict[int, tuple[type, str, str]] = {_id(cls): (cls, kind, name)
                                                 for cls, kind, name in _KNOWN_TYPES}

# The limits this process keeps itself. This file imports nothing of course/, so they are
# constants here, each equal to its value in course/sandbox/limits.py's CHILD_OWN_LIMITS
# (course/tests/test_layout.py checks it); the memory and file limits come in the request.
MAX_ITEMS = 50_000  # elements of arrays and items of sequences described in one value, all told
MAX_DEPTH = 6
MAX_STEPS = 10_000  # env steps in one probe before the env refuses (an endless loop of steps)
CORE_FILE_BYTES = 0  # no core file: it would be the child's memory, written to disk


def apply_limits(memory_limit_mb: int, file_limit_mb: int) -> None:
    """Cap this process's address space and file sizes before any student code runs (the
    limits are the grader's, ``course/sandbox/limits.py``, sent in the request; a file past its
    limit fails with EFBIG, since Python ignores SIGXFSZ)."""
    try:
        import resource
    except ImportError:  # not on POSIX: no limits beyond the grader's timeout
        return
    limit = memory_limit_mb * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    resource.setrlimit(resource.RLIMIT_CORE, (CORE_FILE_BYTES, CORE_FILE_BYTES))
    file_limit = file_limit_mb * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_FSIZE, (file_limit, file_limit))
    try:  # when a container runs out of memory, its kernel kills this process, not the grader
        with open("/proc/self/oom_score_adj", "w") as adjust:
            adjust.write("1000")
    except OSError:
        pass


# --- describing values as plain data -------------------------------------------------------------

def describe(value: Any, depth: int = 0, budget: list[int] | None = None) -> dict[str, Any]:
    """A JSON-ready description of a value: what the grader needs to judge it, nothing live.

    The kind comes from the value's exact type (``KNOWN_TYPES``); an instance of a subclass or
    of any other type is kind "other" with the type "other:<its name>", which equals no known
    type's name. ``budget`` counts the array elements and sequence items still to describe
    (``MAX_ITEMS`` for one value): past it, arrays lose their values and sequences their items,
    and the checks say the value is too long to check.
    """
    budget = [MAX_ITEMS] if budget is None else budget
    cls = _type(value)
    known = KNOWN_TYPES.get(_id(cls))
    if known is None or known[0] is not cls:
        return _describe_other(value, cls, depth, budget)
    _, kind, name = known
    if kind == "none":
        return {"kind": "none", "type": name}
    if kind == "bool":
        return {"kind": "bool", "type": name, "value": _bool(value)}
    if kind == "int":
        return {"kind": "int", "type": name, "value": _int(value)}
    if kind == "float":
        return {"kind": "float", "type": name, "value": _float(value)}
    if kind == "str":
        return {"kind": "str", "type": name, "value": value[:200]}
    if kind == "array":
        return _describe_array(value, name, _str(_ARRAY_DTYPE.__get__(value)), budget)
    if kind == "tensor":
        with _NO_TORCH_FUNCTION():
            array = _TENSOR_BASE.cpu(_TENSOR_BASE.detach(value))
            numeric = _TENSOR_BASE.double(array) if _TENSOR_BASE.is_floating_point(array) \
                else array
            return _describe_array(
                _TENSOR_BASE.numpy(numeric), name,
                _str(_TENSOR_DTYPE.__get__(value)).replace("torch.", ""), budget,
                extra={"device": _str(_TENSOR_DEVICE.__get__(value)),
                       "requires_grad": _bool(_TENSOR_REQUIRES_GRAD.__get__(value))})
    return _describe_sequence(value, name, list if cls is list else tuple, depth, budget)


def _describe_sequence(value: Any, type_name: str, base: type, depth: int,
                       budget: list[int]) -> dict[str, Any]:
    """Items read through list's or tuple's own methods, which a subclass cannot override."""
    if depth >= MAX_DEPTH:
        return {"kind": "other", "type": type_name, "repr": "(nested too deep)"}
    length = (_LIST_LEN if base is list else _TUPLE_LEN)(value)
    head = (_LIST_SLICE if base is list else _TUPLE_SLICE)(value, slice(0, max(budget[0], 0)))
    items = []
    for item in head:  # an item costs one, and what it holds more: stop when the budget is spent
        if budget[0] <= 0:
            break
        budget[0] -= 1
        items.append(describe(item, depth + 1, budget))
    return {"kind": "sequence", "type": type_name, "length": length, "items": items}


def _describe_other(value: Any, cls: type, depth: int, budget: list[int]) -> dict[str, Any]:
    type_name = f"other:{_QUALNAME.__get__(cls)[:100]}"
    # A subclass of list or tuple (a namedtuple, say) is still a sequence, read through the base
    # type's methods; its type name says it is no list.
    for base in (list, tuple):
        if _issubclass(cls, base):
            return _describe_sequence(value, type_name, base, depth, budget)
    try:
        text = repr(value)[:200]
    except Exception:  # a student object whose repr fails
        text = "(no repr)"
    return {"kind": "other", "type": type_name, "repr": text}


def _describe_array(array: Any, type_name: str, dtype: str, budget: list[int],
                    extra: dict[str, Any] | None = None) -> dict[str, Any]:
    described = {"kind": "array", "type": type_name, "dtype": dtype, "shape": list(array.shape),
                 **(extra or {})}
    if array.dtype.kind in "biuf" and array.size <= budget[0]:
        budget[0] -= array.size
        described["values"] = array.astype(float).ravel().tolist()
    return described


def describe_error(error: BaseException, function: Any = None) -> dict[str, Any]:
    """What went wrong, for the student: the exception and the frames in the workspace's files."""
    workspace = str(Path.cwd())
    frames = [frame for frame in traceback.extract_tb(error.__traceback__)
              if frame.filename.startswith(workspace)]
    lines = traceback.format_list(frames) + traceback.format_exception_only(type(error), error)
    described = {
        "type": type(error).__name__,
        "message": str(error)[:2000],
        "traceback": "".join(lines).replace(workspace + os.sep, "")[-4000:],
        "where": (f"{Path(frames[-1].filename).name}, line {frames[-1].lineno}, in "
                  f"{frames[-1].name}") if frames else None,
    }
    if isinstance(error, OSError) and error.errno is not None:
        described["errno"] = error.errno  # a full disk or too large a file has its own message
    if isinstance(error, SyntaxError):
        described["where"] = f"{Path(error.filename or '?').name}, line {error.lineno}"
        described["text"] = (error.text or "").strip()[:200]
    if isinstance(error, SystemExit):
        described["message"] = f"the code called sys.exit({error.code!r})"
    if isinstance(error, TypeError) and function is not None:
        try:
            described["signature"] = f"{function.__name__}{inspect.signature(function)}"
        except (TypeError, ValueError):
            pass
    return described


# --- loading the student's modules ---------------------------------------------------------------

class ImportFailed(Exception):
    """The student's module could not be imported; ``details`` says why."""

    def __init__(self, module: str, details: dict[str, Any]) -> None:
        super().__init__(f"importing {module}.py failed")
        self.module = module
        self.details = details


_import_failures: dict[str, ImportFailed] = {}


def module_from_source(name: str, source: str, filename: str) -> Any:
    """A module made from source text (the handout's starter), not from the workspace's file."""
    module = types.ModuleType(name)
    module.__file__ = filename
    sys.modules[name] = module  # while it runs: dataclasses look their module up
    try:
        exec(compile(source, filename, "exec"), module.__dict__)
    finally:
        sys.modules.pop(name, None)
    return module


def load(module: str, fallback_run_episode: str | None = None) -> Any:
    """Import a student module once; a failure is remembered rather than re-run for each probe.

    When ``trainer`` is loaded and the student's ``run_episode.py`` does not import, the handout's
    starter stands in for it, so a broken run_episode.py does not cost the relabeling points.
    """
    if module in _import_failures:
        raise _import_failures[module]
    if module == "trainer" and fallback_run_episode and "run_episode" not in sys.modules:
        try:
            load("run_episode")
        except ImportFailed:
            stand_in = module_from_source("run_episode", fallback_run_episode,
                                          "handout/run_episode.py")
            sys.modules["run_episode"] = stand_in
    try:
        return importlib.import_module(module)
    except BaseException as error:  # SyntaxError, SystemExit and anything else at import
        sys.modules.pop(module, None)
        failure = ImportFailed(module, describe_error(error))
        _import_failures[module] = failure
        raise failure from None


# --- recording stand-ins -----------------------------------------------------------------------

class RecordingBuffer:
    """A replay buffer that records what ``add`` was given, described at once: like the real
    one, which copies, it keeps the values of that moment, so a caller may reuse its arrays.

    Past ``max_adds`` adds it only counts them (``made``), so a flood of adds costs neither
    process memory: the check fails, saying how many were made.
    """

    def __init__(self, max_adds: int) -> None:
        self.records: list[dict[str, Any]] = []
        self.max_adds = max_adds
        self.made = 0

    def add(self, observation: Any, action: Any, reward: Any, next_observation: Any) -> None:
        self.made += 1
        if self.made <= self.max_adds:
            self.records.append({"obs": describe(observation), "action": describe(action),
                                 "reward": describe(reward),
                                 "next_obs": describe(next_observation)})

    def __len__(self) -> int:
        return self.made

    @property
    def size(self) -> int:
        return self.made


def make_reward_function(kind: str, state_dim: int) -> Any:
    """The env_reward_function handed to update_replay_buffer, as trainer.train builds it."""
    import numpy as np

    if kind == "distance":
        def distance(achieved_goal: Any, desired_goal: Any) -> float:
            achieved = np.asarray(achieved_goal, np.float64)
            return float(-np.abs(achieved - np.asarray(desired_goal, np.float64)).sum())

        return distance
    if kind == "bit_flip":
        from bit_flip_env import BitFlipEnv

        env = BitFlipEnv(num_bits=state_dim)
    elif kind == "sawyer":
        from sawyer_action_discretize import make_sawyer_reach_discrete

        env = make_sawyer_reach_discrete()
    else:
        raise ValueError(f"unknown reward kind {kind!r}")
    return lambda achieved_goal, desired_goal: env.compute_reward(achieved_goal, desired_goal, None)


class Skip(Exception):
    """The probe cannot run here (e.g. MuJoCo missing). The grading process decides whether the
    test is skipped: it checks itself whether it can build ``environment``."""

    def __init__(self, reason: str, environment: str) -> None:
        super().__init__(reason)
        self.environment = environment


# Limits of this process, as MAX_ITEMS above: equal to course/sandbox/limits.py's CHILD_OWN_LIMITS.
ADDS_FACTOR = 10  # a probe records at most this many times the adds a correct solution makes,
MAX_EXTRA_ADDS = 20_000  # and at most this many more (the probes of 1000 draws make 5,000-13,000)


def max_adds(args: dict[str, Any]) -> int:
    """How many adds a relabel probe records: a generous margin over what is expected, small
    enough that the grading process reads the records of a flood in a few hundred MB at most."""
    copies = {"no_hindsight": 0, "final": 1}.get(args["her_type"], args["num_relabeled"])
    expected = len(args["actions"]) * (1 + max(int(copies), 1))
    return min(ADDS_FACTOR * expected, expected + MAX_EXTRA_ADDS)


# --- the probes --------------------------------------------------------------------------------

def probe_relabel(args: dict[str, Any], request: dict[str, Any]) -> dict[str, Any]:
    """update_replay_buffer on an episode built like run_episode builds one."""
    states = [np.array(state, dtype=np.float32) for state in args["states"]]
    goal = np.array(args["goal"], dtype=np.float32)
    # As run_episode does: next_state of step t is the state of step t + 1 (the same object), and
    # every transition holds the same goal array.
    episode = [(states[t], int(args["actions"][t]), float(args["rewards"][t]), states[t + 1], goal)
               for t in range(len(args["actions"]))]
    # Described before and after the call; the grading process compares the two descriptions
    # (no comparison runs here, where student code could patch it).
    before = describe(episode)
    try:
        reward_function = make_reward_function(args["reward"], len(goal))
    except ImportError as error:
        raise Skip(f"{args['reward']} environment unavailable: {error}", args["reward"]) from None
    trainer = load("trainer", request["starters"].get("run_episode.py"))
    her_type = trainer.HERType(args["her_type"]) if args["as_enum"] else args["her_type"]
    buffer = RecordingBuffer(max_adds(args))
    function = trainer.update_replay_buffer
    try:
        function(buffer, episode, her_type, reward_function, args["num_relabeled"])
    except BaseException as error:
        raise StudentError(describe_error(error, function)) from None
    return {"adds": buffer.records, "adds_made": buffer.made, "max_adds": buffer.max_adds,
            "episode_before": before, "episode_after": describe(episode)}


class StudentError(Exception):
    """The student's function raised; ``details`` is the described error."""

    def __init__(self, details: dict[str, Any]) -> None:
        super().__init__(details["message"])
        self.details = details


def make_scripted_env(spec: dict[str, Any]) -> Any:
    """A goal env following a script: state += delta[action]; rewards and end flags per step."""
    import gymnasium as gym
    import numpy as np

    dim = len(spec["start"])

    class ScriptedEnv(gym.Env):
        def __init__(self) -> None:
            box = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float64)
            self.observation_space = gym.spaces.Dict(
                {key: box for key in ("observation", "achieved_goal", "desired_goal")})
            self.action_space = gym.spaces.Discrete(len(spec["deltas"]))
            self.deltas = np.array(spec["deltas"], dtype=np.float64)
            self.dtype = np.dtype(spec["obs_dtype"])
            self.t = 0
            self.state = np.zeros(dim)

        def _observation(self) -> dict[str, Any]:
            return {"observation": self.state.astype(self.dtype),
                    "achieved_goal": self.state.astype(self.dtype),
                    "desired_goal": np.array(spec["goal"], dtype=self.dtype)}

        def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[dict, dict]:
            super().reset(seed=seed)
            self.t = 0
            self.state = np.array(spec["start"], dtype=np.float64)
            return self._observation(), {"successful_this_state": False, "is_success": False}

        def step(self, action: Any) -> tuple[dict, float, bool, bool, dict]:
            index = int(action)
            self.state = self.state + self.deltas[index]
            step = min(self.t, len(spec["rewards"]) - 1)  # past the script: its last step again
            self.t += 1
            success = bool(spec["success"][step])
            info = {"successful_this_state": success, "is_success": success}
            return (self._observation(), float(spec["rewards"][step]),
                    bool(spec["terminated"][step]), bool(spec["truncated"][step]), info)

    return ScriptedEnv()


def make_recording_env(inner: Any, timeline: list[dict[str, Any]]) -> Any:
    """Wraps an env and logs every reset and step on ``timeline``: what the agent did."""
    import gymnasium as gym
    import numpy as np

    class RecordingEnv(gym.Wrapper):
        def __init__(self) -> None:
            super().__init__(inner)
            self.steps = 0

        def reset(self, **kwargs: Any) -> Any:
            observation, info = self.env.reset(**kwargs)
            timeline.append({"event": "reset",
                             "state": np.asarray(observation["observation"], float).tolist(),
                             "goal": np.asarray(observation["desired_goal"], float).tolist()})
            return observation, info

        def step(self, action: Any) -> Any:
            self.steps += 1
            if self.steps > MAX_STEPS:
                raise RuntimeError(f"the env was stepped more than {MAX_STEPS} times in one "
                                   "probe: does the loop ever stop?")
            entry = {"event": "step", "action": describe(action)}
            timeline.append(entry)
            observation, reward, terminated, truncated, info = self.env.step(action)
            entry.update(state=np.asarray(observation["observation"], float).tolist(),
                         reward=float(reward), terminated=bool(terminated),
                         truncated=bool(truncated), success=bool(info["successful_this_state"]))
            return observation, reward, terminated, truncated, info

    return RecordingEnv()


def make_linear_q(weights: list[list[float]], bias: list[float],
                  timeline: list[dict[str, Any]]) -> Any:
    """Q(x) = W x + b, a torch module that logs each input it is given on ``timeline``."""
    from torch import nn

    class LinearQ(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.calls = 0
            self.linear = nn.Linear(len(weights[0]), len(weights))
            with torch.no_grad():
                self.linear.weight.copy_(torch.tensor(weights, dtype=torch.float32))
                self.linear.bias.copy_(torch.tensor(bias, dtype=torch.float32))

        def forward(self, x: Any) -> Any:
            self.calls += 1
            if self.calls > MAX_STEPS:  # the timeline stays bounded, as the env's steps do
                raise RuntimeError(f"q_net was called more than {MAX_STEPS} times in one probe: "
                                   "call it once per step")
            # The gradient state as torch holds it, read by the function taken at start (a
            # patched torch.is_grad_enabled changes nothing).
            timeline.append({"event": "forward", "input": describe(x),
                             "grad_enabled": _bool(_is_grad_enabled())})
            return self.linear(x)

    return LinearQ()


def probe_run_episode(args: dict[str, Any], request: dict[str, Any]) -> dict[str, Any]:
    """run_episode on a scripted env or on the bit-flip env, with a linear Q-network."""
    if args["env"] == "bit_flip":
        from bit_flip_env import BitFlipEnv

        inner = BitFlipEnv(num_bits=args["num_bits"])
        inner.reset(seed=args["env_seed"])
    else:
        inner = make_scripted_env(args["script"])
    timeline: list[dict[str, Any]] = []
    env = make_recording_env(inner, timeline)
    q_net = make_linear_q(args["weights"], args["bias"], timeline)
    module = load("run_episode")
    function = module.run_episode
    returned = []
    for call in range(args.get("calls", 1)):
        timeline.append({"event": "call", "index": call})
        try:
            value = function(env, q_net, args["steps_per_episode"])
        except BaseException as error:
            raise StudentError(describe_error(error, function)) from None
        returned.append(describe(value))
    return {"returned": returned, "timeline": timeline}


def flat_values(value: Any, limit: int) -> list[float] | None:
    """A value of training as a flat list of floats, compact where ``describe`` is verbose (the
    training record holds some 30,000 values); None marks one that is no array of numbers or
    holds more than ``limit`` of them."""
    import numpy as np

    try:
        torch = sys.modules.get("torch")
        if torch is not None and isinstance(value, torch.Tensor):
            value = value.detach().cpu()
        array = np.asarray(value, dtype=np.float64)
        if array.size > limit:
            return None
        return array.ravel().tolist()
    except Exception:  # a student object that is no array of numbers
        return None


class TrainingRecorder:
    """What the student's two functions hand the given ``train``, in order, as plain numbers:
    each episode ``run_episode`` returns and each ``add`` that ``update_replay_buffer`` makes.
    The grading process checks them against its own environment and replays them (see
    ``graded_tests.replay``). Past ``max_episodes`` episodes or ``max_adds`` adds it stops
    recording and says so in ``too_many``; a value of over ``max_values`` numbers is recorded as
    None, so the record stays a few MB whatever the student's code returns."""

    def __init__(self, max_episodes: int, max_adds: int, max_values: int) -> None:
        self.max_episodes = max_episodes
        self.max_adds = max_adds
        self.max_values = max_values
        self.episodes: list[dict[str, Any] | None] = []
        self.updates: list[list[list[list[float] | None]]] = []  # the adds of each call
        self.adds = 0
        self.outside_adds = 0  # adds through a buffer whose update_replay_buffer call returned
        self.too_many: str | None = None

    def episode(self, value: Any, steps_per_episode: int) -> None:
        """Records the transitions of one value run_episode returned (None: not a sequence)."""
        if self.too_many:
            return
        if len(self.episodes) >= self.max_episodes:
            self.too_many = "episodes"
            return
        try:
            experience = value[0]
            length = len(experience)
            # One transition past steps_per_episode is enough to show that there were too many.
            steps = [self._transition(experience[t])
                     for t in range(min(length, steps_per_episode + 1))]
        except Exception:  # no (episode_experience, ...) sequence of transitions
            self.episodes.append(None)
            return
        self.episodes.append({"length": length, "steps": steps})

    def _transition(self, transition: Any) -> list[list[float] | None] | None:
        try:
            state, action, reward, next_state, goal = transition
        except Exception:  # not five values
            return None
        return [flat_values(x, self.max_values) for x in (state, action, reward, next_state, goal)]

    def buffer(self, inner: Any) -> RecordingForwarder:
        """The buffer handed to one call of update_replay_buffer, recording its adds."""
        self.updates.append([])
        return RecordingForwarder(inner, self, self.updates[-1])

    def add(self, adds: list[Any], values: tuple[Any, Any, Any, Any]) -> None:
        if self.too_many:
            return
        if self.adds >= self.max_adds:
            self.too_many = "adds"
            return
        self.adds += 1
        adds.append([flat_values(x, self.max_values) for x in values])

    def data(self) -> dict[str, Any]:
        return {"episodes": self.episodes, "updates": self.updates, "too_many": self.too_many,
                "outside_adds": self.outside_adds,
                "limits": {"episodes": self.max_episodes, "adds": self.max_adds,
                           "values": self.max_values}}


class RecordingForwarder:
    """The real replay buffer behind a recorder: each ``add`` is recorded, with the values of
    that moment, then forwarded, so the child's training goes on as the student's code wants."""

    def __init__(self, inner: Any, recorder: TrainingRecorder, adds: list[Any]) -> None:
        self._inner = inner
        self._recorder = recorder
        self._adds: list[Any] | None = adds  # None once update_replay_buffer has returned

    def add(self, observation: Any, action: Any, reward: Any, next_observation: Any) -> None:
        if self._adds is None:
            self._recorder.outside_adds += 1
        else:
            self._recorder.add(self._adds, (observation, action, reward, next_observation))
        self._inner.add(observation, action, reward, next_observation)

    def close(self) -> None:
        self._adds = None

    def __len__(self) -> int:
        return len(self._inner)

    def __getattr__(self, name: str) -> Any:  # size, capacity, obs_dim, ... of the real buffer
        if name.startswith("_"):  # also _inner itself, on a copy made without __init__
            raise AttributeError(name)
        return getattr(self._inner, name)


def given_trainer(starters: dict[str, str]) -> Any:
    """The handout's trainer.py as a module of its own, made before any student code is imported.

    Its ``from ... import`` lines bind the genuine given classes (``QNetwork``, ``ReplayBuffer``)
    now, so a submission that rebinds them at import changes nothing here, and its
    ``run_episode`` import is met by the handout's starter; ``probe_train`` then puts the
    student's two functions in.
    """
    episode_stand_in = module_from_source("run_episode", starters["run_episode.py"],
                                          "handout/run_episode.py")
    sys.modules["run_episode"] = episode_stand_in
    try:
        return module_from_source("_given_trainer", starters["trainer.py"], "handout/trainer.py")
    finally:
        del sys.modules["run_episode"]  # the student's own run_episode.py is imported next


def probe_train(args: dict[str, Any], request: dict[str, Any]) -> dict[str, Any]:
    """The handout's ``train`` on bit flipping, with the student's ``update_replay_buffer`` and
    ``run_episode``, recording every episode run_episode returns and every add update_replay_buffer
    makes (``TrainingRecorder``): the grading process checks them and trains its own network from
    them, so nothing of this process's network is graded. The success rates of training are
    reported as context only."""
    given = request["given_trainer"]
    env = request["given_env"](args["num_bits"])  # BitFlipEnv, taken before student code ran
    episode_module = load("run_episode")
    student = load("trainer", request["starters"].get("run_episode.py"))
    relabel = student.update_replay_buffer
    collect = episode_module.run_episode
    recorder = TrainingRecorder(args["max_episodes"], args["max_adds"], args["max_values"])

    def update_replay_buffer(replay_buffer: Any, episode_experience: Any, her_type: Any,
                             env_reward_function: Any, num_relabeled: int = 4) -> None:
        # What the handout's train hands over: a member of the submission's own HERType.
        try:
            her_type = student.HERType(her_type.value)
        except Exception:  # no usable HERType in the submission: the given enum's member
            pass
        buffer = recorder.buffer(replay_buffer)
        try:
            relabel(buffer, episode_experience, her_type, env_reward_function, num_relabeled)
        finally:
            buffer.close()

    def run_episode(env: Any, q_net: Any, steps_per_episode: int) -> Any:
        value = collect(env, q_net, steps_per_episode)
        recorder.episode(value, steps_per_episode)
        return value

    given.update_replay_buffer = update_replay_buffer
    given.run_episode = run_episode
    with tempfile.TemporaryDirectory(dir=".") as run_dir:
        try:
            settings = given.TrainConfig(num_epochs=args["num_epochs"],
                                         her_type=args["her_type"],
                                         num_episodes=args["num_episodes"],
                                         random_seed=args["seed"])
            given.configure_torch(settings.device)
            result = given.train(env, run_dir, settings, steps_per_episode=args["num_bits"],
                                 progress=False)
        except BaseException as error:
            raise StudentError(describe_error(error)) from None
    return {"success_rates": [float(stats.success_rate) for stats in result.history],
            **recorder.data()}


PROBES = {"relabel": probe_relabel, "run_episode": probe_run_episode, "train": probe_train}


def seed_everything(seed: int) -> None:
    import numpy as np
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def hide_records(fd: int) -> int:
    """Move the records' descriptor to a random number above the usual ones, close-on-exec."""
    import fcntl

    try:
        moved = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, random.SystemRandom().randrange(300, 1000))
    except OSError:  # a descriptor limit below 1000: any free number above the usual ones
        moved = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10)
    os.close(fd)
    return moved


def main() -> None:
    # Before any student code: the request is read from stdin and stdin closed, nothing of it is
    # left in sys.argv, and the records go through a descriptor with no path.
    request = json.loads(sys.stdin.buffer.read().decode("utf-8"))
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.close(devnull)
    sys.argv = [""]
    records_fd = hide_records(request.pop("records_fd"))
    token = request.pop("token")
    apply_limits(request["memory_limit_mb"], request["file_limit_mb"])

    def emit(record: dict[str, Any]) -> None:
        os.write(records_fd, (json.dumps({**record, "token": token}) + "\n").encode("utf-8"))

    if any(probe["kind"] == "train" for probe in request["probes"]):
        from bit_flip_env import BitFlipEnv

        request["given_env"] = BitFlipEnv
        request["given_trainer"] = given_trainer(request["starters"])

    for probe in request["probes"]:
        emit({"id": probe["id"], "event": "start"})
        try:
            seed_everything(probe.get("seed", 0))
            data = PROBES[probe["kind"]](probe["args"], request)
        except ImportFailed as failure:
            emit({"id": probe["id"], "event": "error", "phase": "import",
                  "module": failure.module, "error": failure.details})
        except StudentError as failure:
            emit({"id": probe["id"], "event": "error", "phase": "call", "error": failure.details})
        except Skip as skip:
            emit({"id": probe["id"], "event": "skipped", "reason": str(skip),
                  "environment": skip.environment})
        except MemoryError as error:
            emit({"id": probe["id"], "event": "error", "phase": "call",
                  "error": describe_error(error)})
        except BaseException as error:  # the student's objects failed while being recorded
            emit({"id": probe["id"], "event": "error", "phase": "record",
                  "error": describe_error(error)})
        else:
            emit({"id": probe["id"], "event": "done", "data": data})
    os.close(records_fd)
    # Skip interpreter teardown (atexit handlers, finalizers the student may have registered).
    os._exit(0)


if __name__ == "__main__":
    main()

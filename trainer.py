"""Goal-conditioned DQN with Hindsight Experience Replay (HER).

One epoch of ``train``:
  1. collect ``num_episodes`` episodes with the greedy policy (``run_episode``);
  2. store each episode in the replay buffer, plus relabeled copies (``update_replay_buffer``);
  3. take ``opt_steps`` DQN gradient steps on minibatches sampled from the buffer;
  4. copy the Q-network's weights into the target network;
  5. log the epoch's success rate, total reward and TD loss to TensorBoard.
"""

from __future__ import annotations

import enum
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import numpy.typing
import torch
from torch import nn

from config import TrainConfig
from q_network import build_q_network, copy_to_target
from replay_buffer import ReplayBuffer
from run_episode import Transition, run_episode
from run_records import EpochStats, RunLog

# reward_function(achieved_goal, desired_goal) -> reward: the environment's own reward, used to
# score a transition against a goal it was not trying to reach.
RewardFunction = Callable[[np.ndarray, np.ndarray], float]


class HERType(str, enum.Enum):
    """Which goals ``update_replay_buffer`` relabels each transition with."""

    NO_HINDSIGHT = "no_hindsight"  # store the episode as it happened, nothing more
    FINAL = "final"  # 1 copy: the goal is the state reached at the end of the episode
    FUTURE = "future"  # num_relabeled copies: goals are states reached later in the episode
    RANDOM = "random"  # num_relabeled copies: goals are states reached anywhere in the episode


def update_replay_buffer(
    replay_buffer: ReplayBuffer,
    episode_experience: Sequence[Transition],
    her_type: HERType | str,
    env_reward_function: RewardFunction,
    num_relabeled: int = 4,
) -> None:
    """Add an episode to the replay buffer, with hindsight relabeled copies if ``her_type`` asks.

    Every transition is stored once with the goal it was collected for. HER then stores extra
    copies of it whose goal is a state the agent *did* reach (the ``next_state`` of a transition
    of the same episode), with the reward recomputed for that goal:
    ``env_reward_function(next_state, new_goal)``.

    Args:
        replay_buffer: where transitions go, with ``replay_buffer.add(concat(state, goal),
            action, reward, concat(next_state, goal))``; it copies the arrays it is given.
        episode_experience: the T transitions ``(state, action, reward, next_state, goal)`` of one
            episode in order, as returned by ``run_episode``; states and goals are float32 arrays
            of shape ``(state_dim,)``. Left unchanged.
        her_type: ``no_hindsight``, ``final``, ``future`` or ``random`` (a ``HERType`` or its
            string value).
        env_reward_function: ``env_reward_function(achieved_goal, desired_goal)`` returns the
            reward for having reached ``achieved_goal`` when the goal is ``desired_goal``.
        num_relabeled: how many relabeled copies of each transition ``future`` and ``random``
            add (k in the HER paper); ``final`` always adds exactly one.
    """
    her_type = HERType(her_type)
    # T, the episode's length. The noqa comments keep the linter quiet about num_steps and t
    # until the TODOs below use them.
    num_steps = len(episode_experience)  # noqa: F841
    for t, (state, action, reward, next_state, goal) in enumerate(episode_experience):  # noqa: B007
        replay_buffer.add(
            np.concatenate([state, goal]), action, reward, np.concatenate([next_state, goal])
        )

        if her_type == HERType.FINAL:
            # Relabel with the goal the episode actually ended at: the state reached by its last
            # transition.
            # BEGIN SOLUTION
            # BEGIN PROMPT
            # TODO: relabel for her_type 'final'
            # Store one more copy of this transition: its goal is the state the episode ended
            # in, and its reward is recomputed for that goal with env_reward_function. Store it
            # the way the original is stored above.
            # Pitfall: a transition holds two states. Which one did the agent reach?
            # END PROMPT
            new_goal = episode_experience[-1][3].copy()
            new_reward = env_reward_function(next_state, new_goal)
            replay_buffer.add(
                np.concatenate([state, new_goal]),
                action,
                new_reward,
                np.concatenate([next_state, new_goal]),
            )
            # END SOLUTION
        elif her_type == HERType.FUTURE:
            # num_relabeled times: relabel with the state reached by a transition drawn uniformly
            # from this transition and the ones after it, t, t + 1, ..., T - 1.
            # BEGIN SOLUTION
            # BEGIN PROMPT
            # TODO: relabel for her_type 'future'
            # Store num_relabeled more copies of this transition, each with its own goal drawn
            # as the comment above says (independently for each copy), and its reward
            # recomputed for that goal as for 'final'. Any source of random numbers will do;
            # runs repeat exactly if train's seed reaches it (random, np.random, torch).
            # Pitfall: check whether your random function includes the upper end of its range,
            # and whether this transition itself is one of the choices.
            # END PROMPT
            for _ in range(num_relabeled):
                future_index = np.random.randint(t, num_steps)
                new_goal = episode_experience[future_index][3].copy()
                new_reward = env_reward_function(next_state, new_goal)
                replay_buffer.add(
                    np.concatenate([state, new_goal]),
                    action,
                    new_reward,
                    np.concatenate([next_state, new_goal]),
                )
            # END SOLUTION
        elif her_type == HERType.RANDOM:
            # num_relabeled times: relabel with the state reached by a transition drawn uniformly
            # from the whole episode, 0, 1, ..., T - 1.
            # BEGIN SOLUTION
            # BEGIN PROMPT
            # TODO: relabel for her_type 'random'
            # As for 'future', with each goal drawn from the whole episode.
            # END PROMPT
            for _ in range(num_relabeled):
                random_index = np.random.randint(0, num_steps)
                new_goal = episode_experience[random_index][3].copy()
                new_reward = env_reward_function(next_state, new_goal)
                replay_buffer.add(
                    np.concatenate([state, new_goal]),
                    action,
                    new_reward,
                    np.concatenate([next_state, new_goal]),
                )
            # END SOLUTION


def td_targets(
    target_net: nn.Module, rewards: torch.Tensor, next_observations: torch.Tensor, gamma: float
) -> torch.Tensor:
    """DQN targets ``r + gamma * max_a' Q_target(s', a')``, clipped to ``[-1 / (1 - gamma), 0]``.

    With rewards in ``[-1, 0]`` no return can fall outside that range, and the clip keeps early,
    wildly wrong target values from feeding on themselves. The buffer stores no done flag, so the
    target bootstraps after every transition (as in the 2021 assignment).
    """
    with torch.no_grad():
        next_q = target_net(next_observations).max(dim=1).values
        lowest_return = -1.0 / (1.0 - gamma) if gamma < 1.0 else -float("inf")
        return (rewards + gamma * next_q).clamp(lowest_return, 0.0)


def advantage_learning_targets(
    target_net: nn.Module,
    observations: torch.Tensor,
    actions: torch.Tensor,
    targets: torch.Tensor,
    alpha: float,
) -> torch.Tensor:
    """Advantage learning (Baird, 1999; Bellemare et al., 2016): ``targets`` lowered by ``alpha``
    times ``max_b Q_target(s, b) - Q_target(s, a)``, how far below the best action the target
    network values the action taken.

    The best action's target is unchanged and every other action's is pushed down, so where DQN
    would settle with a gap ``g`` between the best action and the next, this settles with about
    ``g / (1 - alpha)``. That matters where the gap is tiny next to the noise of the updates (bit
    flipping with hundreds of bits), since the greedy action is decided by the gap's sign alone.
    It is applied to ``td_targets``' clipped targets, so a target may end below their range.
    Shapes: observations ``(B, obs_dim)``, actions ``(B,)`` int64, targets ``(B,)``.
    """
    with torch.no_grad():
        q_values = target_net(observations)
        best = q_values.max(dim=1).values
        taken = q_values.gather(1, actions.unsqueeze(1)).squeeze(1)
        return targets - alpha * (best - taken)


def optimize_q_network(
    q_net: nn.Module,
    target_net: nn.Module,
    optimizer: torch.optim.Optimizer,
    replay_buffer: ReplayBuffer,
    opt_steps: int,
    batch_size: int,
    gamma: float,
    device: torch.device,
    advantage_learning: float = 0.0,
) -> float:
    """Take ``opt_steps`` gradient steps on the mean squared TD error; return the mean loss.

    The target network does not change during these steps, so the minibatches of all of them are
    sampled together and their TD targets computed in one forward pass: the same updates as
    sampling one minibatch per step, with far less per-call overhead. ``advantage_learning``
    above 0 changes the targets as ``advantage_learning_targets`` says.
    """
    if opt_steps == 0:
        return float("nan")
    batch = replay_buffer.sample(opt_steps * batch_size)
    observations, actions, rewards, next_observations = (
        torch.from_numpy(array).to(device) for array in batch
    )
    targets = td_targets(target_net, rewards, next_observations, gamma)
    if advantage_learning > 0:
        targets = advantage_learning_targets(target_net, observations, actions, targets,
                                             advantage_learning)
    losses = []
    for step in range(opt_steps):
        rows = slice(step * batch_size, (step + 1) * batch_size)
        q_taken = q_net(observations[rows]).gather(1, actions[rows].unsqueeze(1)).squeeze(1)
        loss = nn.functional.mse_loss(q_taken, targets[rows])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        losses.append(loss.detach())
    return torch.stack(losses).mean().item()


class EpsilonGreedy(nn.Module):
    """The exploring behaviour policy: ``q_net``'s greedy action, or with probability
    ``epsilon`` a uniformly random one.

    It is a network whose Q-values are ``q_net``'s, except that a row explores by being replaced
    with random numbers, whose argmax is a uniformly random action. So ``run_episode``, which
    takes the argmax, explores without knowing it.
    """

    def __init__(self, q_net: nn.Module, epsilon: float, seed: int) -> None:
        super().__init__()
        self.q_net = q_net
        self.epsilon = epsilon
        self.generator = torch.Generator().manual_seed(seed)

    def forward(self, state_and_goal: torch.Tensor) -> torch.Tensor:
        q_values = self.q_net(state_and_goal)
        explore = torch.rand(q_values.shape[0], 1, generator=self.generator) < self.epsilon
        noise = torch.rand(q_values.shape, generator=self.generator)
        return torch.where(explore.to(q_values.device), noise.to(q_values.device), q_values)


def seed_everything(seed: int) -> None:
    """Seed every global random source a solution might use: ``random``, NumPy and torch."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def configure_torch(device: str) -> None:
    """Process-wide torch settings for training a small network fast; call it once, before
    ``train`` (``main.py`` does)."""
    if torch.device(device).type == "cpu":
        # A network this small trains as fast on one thread as on several: the work per layer is
        # too little to pay for the threads' synchronisation, which can also slow it down.
        torch.set_num_threads(1)
        # Adam's moment estimates of dead ReLU units decay into denormal floats, which the CPU
        # handles very slowly; flushing them to zero changes values below 1e-38 only.
        torch.set_flush_denormal(True)


@dataclass
class TrainResult:
    history: list[EpochStats]
    q_net: nn.Module
    interrupted: bool  # True if training stopped early on Ctrl-C
    checkpoint_path: Path


def train(
    env: gym.Env,
    run_dir: str | Path,
    config: TrainConfig,
    *,
    steps_per_episode: int,
    buffer_dtype: np.typing.DTypeLike = np.float32,
    progress: bool | None = None,
) -> TrainResult:
    """Train a goal-conditioned DQN on ``env`` with the settings ``config``, logging to
    TensorBoard in ``run_dir``.

    Args:
        env: a goal-conditioned env with a ``Discrete`` action space, observation dicts (see
            ``run_episode``) and ``compute_reward(achieved_goal, desired_goal, info)``.
        run_dir: folder for the TensorBoard events, ``config.json`` and ``q_network.pt``.
        config: the run's settings (``config.TrainConfig``; ``main.py``'s flags). ``train``
            reads ``her_type``, ``num_epochs``, ``num_episodes``, ``num_relabeled``,
            ``opt_steps``, ``batch_size``, ``buffer_size``, ``gamma``, ``advantage_learning``,
            ``lr``, ``hidden_dim``, ``q_network``, ``epsilon``, ``device``, ``random_seed`` and
            ``log_interval``.
            Above 0, ``epsilon`` makes collecting explore, and the logged success rate and total
            reward then come from ``num_episodes`` extra greedy episodes, which are not stored.
        steps_per_episode: the most steps of one episode.
        buffer_dtype: dtype the replay buffer stores observations in; ``np.uint8`` is exact for
            bit vectors and takes a quarter of the memory of float32.
        progress: show a progress bar (True), print a line every tenth of the run (False), or
            choose by whether stderr is a terminal (None).

    Returns:
        A ``TrainResult`` with the per-epoch statistics and the trained Q-network.
    """
    her_type = HERType(config.her_type)
    device = torch.device(config.device)
    seed = config.random_seed
    seed_everything(seed)
    env.reset(seed=seed)
    env.action_space.seed(seed)

    state_dim = env.observation_space["observation"].shape[0]
    num_actions = env.action_space.n
    kind, hidden_dim = config.q_network, config.hidden_dim
    q_net = build_q_network(kind, state_dim, num_actions, hidden_dim).to(device)
    target_net = build_q_network(kind, state_dim, num_actions, hidden_dim).to(device)
    copy_to_target(q_net, target_net)
    behaviour_net = EpsilonGreedy(q_net, config.epsilon, seed) if config.epsilon > 0 else q_net
    optimizer = torch.optim.Adam(q_net.parameters(), lr=config.lr, fused=True)
    replay_buffer = ReplayBuffer(config.buffer_size, 2 * state_dim, seed=seed,
                                 storage_dtype=buffer_dtype)

    def reward_function(achieved_goal: np.ndarray, desired_goal: np.ndarray) -> float:
        return env.compute_reward(achieved_goal, desired_goal, None)

    flags = config.to_dict() | {"steps_per_episode": steps_per_episode,
                                "buffer_dtype": np.dtype(buffer_dtype).name}
    env_steps = 0
    with RunLog(Path(run_dir), flags, config.num_epochs, q_net,
                log_interval=config.log_interval, progress=progress) as log:
        for epoch in log.epochs():
            start = time.perf_counter()
            successes = 0
            total_reward = 0.0
            # 1-2. Collect episodes and store them, relabeled as her_type says.
            for _ in range(config.num_episodes):
                episode_experience, episodic_return, succeeded = run_episode(
                    env, behaviour_net, steps_per_episode
                )
                update_replay_buffer(replay_buffer, episode_experience, her_type,
                                     reward_function, config.num_relabeled)
                env_steps += len(episode_experience)
                if config.epsilon == 0:  # greedy episodes: they are also the evaluation
                    successes += int(succeeded)
                    total_reward += episodic_return
            if config.epsilon > 0:  # exploring episodes say little of the greedy policy
                for _ in range(config.num_episodes):
                    _, episodic_return, succeeded = run_episode(env, q_net, steps_per_episode)
                    successes += int(succeeded)
                    total_reward += episodic_return

            # 3-4. Learn from the buffer, then refresh the target network.
            td_loss = optimize_q_network(q_net, target_net, optimizer, replay_buffer,
                                         config.opt_steps, config.batch_size, config.gamma,
                                         device, config.advantage_learning)
            copy_to_target(q_net, target_net)

            # 5. Log the epoch.
            log.record(EpochStats(
                epoch=epoch,
                success_rate=successes / config.num_episodes,
                total_reward=total_reward,
                td_loss=td_loss,
                seconds=time.perf_counter() - start,
                env_steps=env_steps,
            ))
    return TrainResult(log.history, q_net, log.interrupted, log.checkpoint_path)

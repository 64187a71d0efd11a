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
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing
import torch
from torch import nn
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

import run_records
from q_network import build_q_network, copy_to_target
from replay_buffer import ReplayBuffer
from run_episode import Transition, run_episode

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


def optimize_q_network(
    q_net: nn.Module,
    target_net: nn.Module,
    optimizer: torch.optim.Optimizer,
    replay_buffer: ReplayBuffer,
    opt_steps: int,
    batch_size: int,
    gamma: float,
    device: torch.device,
) -> float:
    """Take ``opt_steps`` gradient steps on the mean squared TD error; return the mean loss.

    The target network does not change during these steps, so the minibatches of all of them are
    sampled together and their TD targets computed in one forward pass: the same updates as
    sampling one minibatch per step, with far less per-call overhead.
    """
    if opt_steps == 0:
        return float("nan")
    batch = replay_buffer.sample(opt_steps * batch_size)
    observations, actions, rewards, next_observations = (
        torch.from_numpy(array).to(device) for array in batch
    )
    targets = td_targets(target_net, rewards, next_observations, gamma)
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


@dataclass
class EpochStats:
    """What ``train`` logs for one epoch."""

    epoch: int
    success_rate: float  # fraction of the epoch's episodes that reached their goal
    total_reward: float  # sum of the returns of the epoch's episodes
    td_loss: float  # mean TD loss of the epoch's gradient steps
    seconds: float  # wall time of the epoch
    env_steps: int  # environment steps taken since the start of training


@dataclass
class TrainResult:
    history: list[EpochStats]
    q_net: nn.Module
    interrupted: bool  # True if training stopped early on Ctrl-C
    checkpoint_path: Path


def train(
    env: gym.Env,
    run_dir: str | Path,
    *,
    num_epochs: int,
    her_type: HERType | str,
    steps_per_episode: int,
    num_relabeled: int = 4,
    num_episodes: int = 16,
    opt_steps: int = 40,
    batch_size: int = 128,
    buffer_size: int = 1_000_000,
    gamma: float = 0.98,
    lr: float = 1e-3,
    hidden_dim: int = 256,
    q_network: str = "mlp",
    epsilon: float = 0.0,
    buffer_dtype: np.typing.DTypeLike = np.float32,
    device: str = "cpu",
    seed: int = 42,
    log_interval: int = 1,
    flags: dict[str, Any] | None = None,
    progress: bool | None = None,
) -> TrainResult:
    """Train a goal-conditioned DQN on ``env``, logging to TensorBoard in ``run_dir``.

    Args:
        env: a goal-conditioned env with a ``Discrete`` action space, observation dicts (see
            ``run_episode``) and ``compute_reward(achieved_goal, desired_goal, info)``.
        run_dir: folder for the TensorBoard events, ``config.json`` and ``q_network.pt``.
        num_epochs: epochs to train (see the module docstring for what one epoch does).
        her_type: the relabeling strategy, see ``HERType``.
        steps_per_episode: the most steps of one episode.
        num_relabeled: relabeled copies per transition for ``future`` and ``random``.
        num_episodes: episodes collected per epoch.
        opt_steps: gradient steps per epoch.
        batch_size: transitions per gradient step.
        buffer_size: capacity of the replay buffer, in transitions.
        gamma: discount factor, in (0, 1].
        lr: Adam learning rate.
        hidden_dim: width of the Q-network's hidden layer.
        q_network: which Q-network, a name from ``q_network.Q_NETWORKS``; ``"mlp"`` is
            ``QNetwork``, the assignment's network.
        epsilon: probability of a random action while collecting episodes; 0 (the 2021
            assignment) always acts greedily. Above 0, the logged success rate and total reward
            come from ``num_episodes`` extra greedy episodes, which are not stored.
        buffer_dtype: dtype the replay buffer stores observations in; ``np.uint8`` is exact for
            bit vectors and takes a quarter of the memory of float32.
        device: torch device of the networks, e.g. ``"cpu"`` or ``"cuda"``.
        seed: seeds the env, the relabeling, the buffer sampling and the network initialisation.
        log_interval: write TensorBoard scalars every this many epochs.
        flags: the settings to record in ``config.json`` and TensorBoard (defaults to the
            arguments of this call).
        progress: show a progress bar (True), print a line every tenth of the run (False), or
            choose by whether stderr is a terminal (None).

    Returns:
        A ``TrainResult`` with the per-epoch statistics and the trained Q-network.
    """
    her_type = HERType(her_type)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    if flags is None:
        flags = {
            "her_type": her_type.value, "num_epochs": num_epochs,
            "steps_per_episode": steps_per_episode, "num_relabeled": num_relabeled,
            "num_episodes": num_episodes, "opt_steps": opt_steps, "batch_size": batch_size,
            "buffer_size": buffer_size, "gamma": gamma, "lr": lr, "hidden_dim": hidden_dim,
            "epsilon": epsilon, "device": device, "seed": seed,
        }
    device = torch.device(device)
    if device.type == "cpu":
        # A network this small trains as fast on one thread as on several: the work per layer is
        # too little to pay for the threads' synchronisation, which can also slow it down.
        torch.set_num_threads(1)
        # Adam's moment estimates of dead ReLU units decay into denormal floats, which the CPU
        # handles very slowly; flushing them to zero changes values below 1e-38 only.
        torch.set_flush_denormal(True)

    seed_everything(seed)
    env.reset(seed=seed)
    env.action_space.seed(seed)

    state_dim = env.observation_space["observation"].shape[0]
    num_actions = env.action_space.n
    q_net = build_q_network(q_network, state_dim, num_actions, hidden_dim).to(device)
    target_net = build_q_network(q_network, state_dim, num_actions, hidden_dim).to(device)
    copy_to_target(q_net, target_net)
    behaviour_net = EpsilonGreedy(q_net, epsilon, seed) if epsilon > 0 else q_net
    optimizer = torch.optim.Adam(q_net.parameters(), lr=lr, fused=True)
    replay_buffer = ReplayBuffer(buffer_size, 2 * state_dim, seed=seed, storage_dtype=buffer_dtype)

    def reward_function(achieved_goal: np.ndarray, desired_goal: np.ndarray) -> float:
        return env.compute_reward(achieved_goal, desired_goal, None)

    # config.json says which code made the run and how far it got: running now, and complete,
    # interrupted or crashed once it ends (see run_records.py).
    provenance = run_records.new_provenance(num_epochs)
    run_records.write_config(run_dir, flags, provenance)
    # Flushed every 10 s (not the default 120 s) so TensorBoard follows a run closely.
    writer = SummaryWriter(log_dir=str(run_dir), flush_secs=10)
    writer.add_text("flags", "\n".join(f"    {k}: {v}" for k, v in flags.items()))
    checkpoint_path = run_dir / "q_network.pt"

    if progress is None:
        progress = sys.stderr.isatty()
    epochs = tqdm(range(num_epochs), desc="epochs", disable=not progress, dynamic_ncols=True)
    print_every = max(1, num_epochs // 10)
    history: list[EpochStats] = []
    env_steps = 0
    interrupted = False
    try:
        for epoch in epochs:
            start = time.perf_counter()
            successes = 0
            total_reward = 0.0
            for _ in range(num_episodes):
                episode_experience, episodic_return, succeeded = run_episode(
                    env, behaviour_net, steps_per_episode
                )
                update_replay_buffer(
                    replay_buffer, episode_experience, her_type, reward_function, num_relabeled
                )
                env_steps += len(episode_experience)
                if epsilon == 0:  # greedy episodes: they are also the evaluation
                    successes += int(succeeded)
                    total_reward += episodic_return
            if epsilon > 0:  # exploring episodes say little of the greedy policy: evaluate it
                for _ in range(num_episodes):
                    _, episodic_return, succeeded = run_episode(env, q_net, steps_per_episode)
                    successes += int(succeeded)
                    total_reward += episodic_return

            td_loss = optimize_q_network(q_net, target_net, optimizer, replay_buffer,
                                         opt_steps, batch_size, gamma, device)
            copy_to_target(q_net, target_net)

            stats = EpochStats(
                epoch=epoch,
                success_rate=successes / num_episodes,
                total_reward=total_reward,
                td_loss=td_loss,
                seconds=time.perf_counter() - start,
                env_steps=env_steps,
            )
            with run_records.interrupts_held():  # Ctrl-C waits: an epoch is logged whole
                history.append(stats)
                if epoch % log_interval == 0 or epoch == num_epochs - 1:
                    _log_scalars(writer, stats)
            if progress:
                epochs.set_postfix(success=f"{stats.success_rate:.2f}",
                                   reward=f"{stats.total_reward:.1f}")
            elif (epoch + 1) % print_every == 0:
                print(f"epoch {epoch + 1}/{num_epochs}  success {stats.success_rate:.2f}  "
                      f"total reward {stats.total_reward:.1f}  td loss {stats.td_loss:.4f}",
                      flush=True)
            if (epoch + 1) % print_every == 0:  # how far a run got, even if it is killed
                provenance["epochs_completed"] = len(history)
                run_records.write_config(run_dir, flags, provenance)
    except KeyboardInterrupt:
        interrupted = True
        print(f"\ninterrupted after {len(history)} epochs", file=sys.stderr, flush=True)
    except Exception as error:
        provenance["error"] = run_records.one_line(error)
        raise
    finally:
        epochs.close()
        if provenance["error"] is not None:
            status = "crashed"
        else:
            status = "complete" if len(history) == num_epochs else "interrupted"
        provenance.update(status=status, epochs_completed=len(history), ended=run_records.now())
        torch.save(
            {"q_network": q_net.state_dict(), "flags": flags, "epochs_completed": len(history),
             "history": [asdict(s) for s in history], "provenance": provenance},
            checkpoint_path,
        )
        run_records.write_config(run_dir, flags, provenance)
        writer.close()
    return TrainResult(history, q_net, interrupted, checkpoint_path)


def _log_scalars(writer: SummaryWriter, stats: EpochStats) -> None:
    writer.add_scalar("eval_metrics/total_reward", stats.total_reward, stats.epoch)
    writer.add_scalar("eval_metrics/success_rate", stats.success_rate, stats.epoch)
    writer.add_scalar("train_metrics/td_loss", stats.td_loss, stats.epoch)
    writer.add_scalar("timing/epoch_seconds", stats.seconds, stats.epoch)
    writer.add_scalar("timing/env_steps", stats.env_steps, stats.epoch)

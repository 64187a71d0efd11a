"""One training run's settings: the only place a default lives.

``TrainConfig`` lists every setting of a run with its default, its help text and what values it
accepts. ``main.py``'s flags are made from it (``build_parser``), ``train`` takes one, and each
run's ``config.json`` is written from it, so a default changed here changes everywhere at once:

    >>> TrainConfig(num_bits=15, her_type="final").num_epochs
    250
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any

from command_line import OneLineErrorParser, float_in, integer_at_least

ENVS = ("bit_flip", "sawyer_reach")
HER_TYPES = ("no_hindsight", "final", "random", "future")
# The --q_network choices: kinds of q_network.build_q_network. Listed here so that parsing the
# flags does not import torch.
Q_NETWORKS = ("mlp", "mlp_deep", "mlp_relative", "bitwise", "bitwise_centred",
              "bitwise_no_summary", "bitwise_pooled")
# Steps of one sawyer_reach episode: the default max_episode_steps of SawyerReachXYEnv, which a
# test checks. Written here too so that reading it does not import MuJoCo.
SAWYER_EPISODE_STEPS = 50


def setting(default: Any, help: str, *, parse: Callable[[str], Any] | None = None,
            choices: tuple[str, ...] | None = None, configuration: bool = True,
            aliases: tuple[str, ...] = ()) -> Any:
    """A field of ``TrainConfig`` with what its flag needs.

    ``configuration=False`` marks a setting that does not change what a run learns (where it
    logs, the device, the seed that tells repeats apart): runs that differ only in those are
    runs of one configuration.
    """
    return field(default=default, metadata={"help": help, "parse": parse, "choices": choices,
                                            "configuration": configuration, "aliases": aliases})


@dataclass(frozen=True)
class TrainConfig:
    """The settings of one training run; see ``python main.py --help``."""

    env: str = setting("bit_flip", "environment: bit_flip or sawyer_reach", choices=ENVS)
    num_bits: int = setting(6, "bits of the state and goal (bit_flip); an episode lasts this "
                                "many steps",
                            parse=integer_at_least(1))
    num_epochs: int = setting(250, "training epochs; one epoch collects episodes, then takes "
                                   "gradient steps", parse=integer_at_least(1))
    her_type: str = setting("no_hindsight", "hindsight relabeling strategy: no_hindsight, final, "
                                    "random or future", choices=HER_TYPES)
    random_seed: int = setting(42, "seeds the environment, the relabeling, the buffer sampling "
                                   "and the network", parse=int, configuration=False,
                               aliases=("--seed",))
    log_dir: str = setting("logs", "parent folder of the run folders", configuration=False)
    run_name: str | None = setting(None, "the run folder's name (default: from the env, bits, "
                                         "her type, a network other than mlp and the seed, "
                                         "e.g. bit_flip_15bits_future_seed42)",
                                   configuration=False)
    num_relabeled: int = setting(4, "relabeled copies per transition for future and random "
                                    "(final adds one)",
                                 parse=integer_at_least(1))
    num_episodes: int = setting(16, "episodes collected per epoch", parse=integer_at_least(1))
    opt_steps: int = setting(40, "gradient steps per epoch", parse=integer_at_least(0))
    batch_size: int = setting(128, "transitions per gradient step", parse=integer_at_least(1))
    buffer_size: int = setting(1_000_000, "replay buffer capacity in transitions (first in, "
                                          "first out)",
                               parse=integer_at_least(1))
    gamma: float = setting(0.98, "discount; TD targets are clipped to [-1/(1-gamma), 0]",
                           parse=float_in(0, 1, low_inclusive=False, high_inclusive=True))
    advantage_learning: float = setting(
        0.0, "advantage learning's alpha: each TD target is lowered by alpha times how far "
             "below the best action the target network values the action taken, which widens "
             "the gap between the best action and the rest (0: plain DQN)",
        parse=float_in(0, 1, low_inclusive=True, high_inclusive=False))
    lr: float = setting(1e-3, "Adam learning rate",
                        parse=float_in(0, float("inf"), low_inclusive=False,
                                       high_inclusive=False))
    hidden_dim: int = setting(256, "hidden units of the Q-network",
                              parse=integer_at_least(1))
    q_network: str = setting(
        "mlp", "mlp: one hidden layer on concat(state, goal); mlp_deep: three; mlp_relative: "
               "one, with goal - state appended; bitwise: one small network shared by all bits, "
               "on each bit's (state, goal) and the fraction of bits that differ; "
               "bitwise_centred: the same with bits as +-1; bitwise_no_summary: on the bit's "
               "(state, goal) alone; bitwise_pooled: with a learned summary of all bits "
               "(bitwise ones: bit_flip only)", choices=Q_NETWORKS)
    epsilon: float = setting(0.0, "probability of a random action while collecting (0: always "
                                  "greedy); above 0 the logged metrics come from num_episodes "
                                  "extra greedy episodes",
                             parse=float_in(0, 1, low_inclusive=True, high_inclusive=True))
    device: str = setting("cpu", "torch device: cpu, cuda, cuda:1, mps; the network is small "
                                 "and the CPU is enough", configuration=False)
    log_interval: int = setting(1, "write the TensorBoard scalars every this many epochs",
                                parse=integer_at_least(1), configuration=False)

    def run_name_or_default(self) -> str:
        """``run_name``, or a name made of what tells this run apart from the usual ones."""
        if self.run_name:
            return self.run_name
        parts = [self.env]
        if self.env == "bit_flip":
            parts.append(f"{self.num_bits}bits")
        parts.append(self.her_type)
        if self.q_network != TrainConfig.q_network:
            parts.append(self.q_network)
        parts.append(f"seed{self.random_seed}")
        return "_".join(parts)

    def steps_per_episode(self) -> int:
        """The most steps of one episode: ``num_bits`` for bit_flip, the Sawyer env's episode
        length for sawyer_reach."""
        return self.num_bits if self.env == "bit_flip" else SAWYER_EPISODE_STEPS

    def buffer_dtype(self) -> str:
        """The dtype the replay buffer stores observations in: bytes for bit vectors (exact,
        and a quarter of the memory of float32), float32 for the Sawyer arm's positions."""
        return "uint8" if self.env == "bit_flip" else "float32"

    def to_dict(self) -> dict[str, Any]:
        """The settings as config.json records them: flag name -> value, with None for a
        setting that does not apply (``num_bits`` of a Sawyer run)."""
        settings = asdict(self)
        if self.env != "bit_flip":
            settings["num_bits"] = None
        return settings


# Settings that do not change what a run learns; config.json's "provenance" is not one either.
NOT_CONFIGURATION = (*(f.name for f in fields(TrainConfig) if not f.metadata["configuration"]),
                     "provenance")
DEFAULTS = TrainConfig()


def build_parser() -> argparse.ArgumentParser:
    """``main.py``'s flags: one per ``TrainConfig`` field, with its default and help."""
    parser = OneLineErrorParser(
        prog="main.py",
        description="Goal-conditioned DQN with Hindsight Experience Replay.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    for spec in fields(TrainConfig):
        meta = spec.metadata
        options: dict[str, Any] = {"dest": spec.name, "help": meta["help"]}
        options["default"] = spec.default if spec.default is not MISSING else None
        if meta["choices"]:
            options["choices"] = meta["choices"]
        if meta["parse"]:
            options["type"] = meta["parse"]
        parser.add_argument(f"--{spec.name}", *meta["aliases"], **options)
    return parser


def from_arguments(args: argparse.Namespace) -> TrainConfig:
    """The ``TrainConfig`` of parsed ``main.py`` flags."""
    return TrainConfig(**{spec.name: getattr(args, spec.name) for spec in fields(TrainConfig)})


def flags_table() -> str:
    """README.md's table of the flags, their defaults and their meaning, in Markdown."""
    rows = ["| flag | default | meaning |", "|---|---|---|"]
    for spec in fields(TrainConfig):
        names = ", ".join(f"`{name}`" for name in (f"--{spec.name}", *spec.metadata["aliases"]))
        default = "from the flags" if spec.default is None else f"`{spec.default}`"
        rows.append(f"| {names} | {default} | {spec.metadata['help']} |")
    return "\n".join(rows)


def parse_config(argv: list[str] | None = None) -> TrainConfig:
    """The ``TrainConfig`` of ``main.py``'s command line (``sys.argv`` if ``argv`` is None)."""
    return from_arguments(build_parser().parse_args(argv))

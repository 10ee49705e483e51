"""The table 3.2 model-free agents: SB3 DQN, DQN-PE, A2C, PPO and sb3-contrib TRPO.

Shared (table 3.2): Adam, learning rate 3e-4, gamma 0.99, policy and value networks (128, 128)
with tanh, batch 2048, L2 0.001. L2 is the loss term 0.001 * sum(w^2) on the *value* network
(for DQN the Q-network) only, as in the dissertation's reference agents (OpenLockLearner-AAAI20,
`update_params` of A2C / PPO / TRPO / DQN), i.e. Adam weight decay 2 * 0.001 on those parameters
and none on the policy. "Batch 2048" is read as the environment steps collected per policy
update for A2C, PPO and TRPO (``n_steps``) and as the replay minibatch for DQN.

Where table 3.2 is silent the reference scripts (OpenLockLearner-AAAI20 ``*_open_lock.py`` and
``core.py``) decide, each a field of `Hyperparameters`: PPO minibatches of 512 for 5 epochs
(``optim_batch_size``, ``optim_epochs``: 20 Adam steps per batch, where SB3's 64 x 10 gives 320),
clip 0.2, learning rate and clip decaying linearly over the iterations (``lr_mult``,
`IterationDecay`); GAE lambda 0.95 for A2C, PPO and TRPO (their ``epsilon``); policy gradients
clipped at norm 40 (A2C, PPO); TRPO's line search halving the step (0.5^k); DQN's target
network synced every 10 updates (``target_update``). Any SB3 constructor argument can be set
per algorithm with an override ``"ppo.batch_size": 64`` (`Hyperparameters.with_overrides`,
typed by SB3's signature), which is how the SB3 defaults stay reachable.
DQN / DQN-PE: replay 10000, epsilon 0.9 -> 0.05 exponentially with interval 50 (see
`howwhy.inference.rl.exploration`), or the reference script's behaviour (``dqn_exploration =
"authors"``). TRPO: max KL 0.01, damping 0.01.
"""

from __future__ import annotations

import collections.abc
import inspect
import math
import numbers
import types
import typing
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import torch
from sb3_contrib import TRPO
from stable_baselines3 import A2C, DQN, PPO
from stable_baselines3.common.logger import Logger
from torch import nn

from howwhy.inference.rl.exploration import EpsilonDQN
from howwhy.inference.rl.names import SB3_ALGORITHMS
from howwhy.inference.rl.per import PrioritizedDQN


@dataclass(frozen=True)
class Hyperparameters:
    """Table 3.2 values as defaults; a quick scale overrides the batch-like sizes only.

    Every value is checked when built (its type, its range, SB3 arguments against SB3's
    signature): a ValueError naming the key, before any learner exists.  Each field's comment
    in the source says where its value comes from.

    Attributes
    ----------
    learning_rate : float
        Adam's learning rate.
    gamma : float
        The discount factor.
    hidden : tuple of int
        The policy and value networks' hidden widths (tanh).
    batch_size : int
        Environment steps per policy update (A2C, PPO, TRPO ``n_steps``); DQN's replay
        minibatch.
    l2 : float
        The L2 weight on the value network (DQN: the Q-network) only.
    replay_size : int
        DQN's replay buffer.
    epsilon_start : float
        DQN's first exploration rate.
    epsilon_end : float
        DQN's last exploration rate.
    epsilon_interval : float
        The interval of its exponential decay.
    learning_starts : int
        DQN steps of random play before training (not in table 3.2).
    dqn_target_update : int
        DQN's target sync period, in gradient updates.
    dqn_exploration : str
        "table" (table 3.2's decaying epsilon) or "authors" (the reference script as it runs).
    max_kl : float
        TRPO's KL bound.
    damping : float
        TRPO's damping.
    trpo_line_search_shrink : float
        TRPO's line-search step fractions 0.5^k.
    gae_lambda : float
        GAE lambda (A2C, PPO, TRPO).
    max_grad_norm : float
        The policy-gradient clip norm (A2C, PPO).
    ppo_minibatch : int
        PPO's minibatch.
    ppo_epochs : int
        PPO's epochs per update.
    ppo_clip : float
        PPO's clip range.
    ppo_linear_decay : bool
        Decay PPO's learning rate and clip range linearly over the iterations
        (``IterationDecay``); False: both constant.
    maml_inner_lr : float
        MAML's inner learning rate.
    maml_support_steps : int
        MAML's support steps per task.
    maml_query_steps : int
        MAML's query steps per task.
    sb3 : dict
        Per-algorithm SB3 constructor arguments, ``{"ppo": {"batch_size": 64}}``; they win
        over the values built from the fields above.

    Raises
    ------
    ValueError
        Naming the key, when a value has the wrong type or range.
    """

    learning_rate: float = 3e-4
    gamma: float = 0.99
    hidden: tuple[int, ...] = (128, 128)
    batch_size: int = 2048
    l2: float = 0.001
    replay_size: int = 10_000
    epsilon_start: float = 0.9
    epsilon_end: float = 0.05
    epsilon_interval: float = 50.0
    learning_starts: int = 1000  # DQN steps of random play before training (not in table 3.2)
    # DQN target sync period in gradient updates: the reference scripts' ``target_update`` 10
    # (SB3 counts env steps: 10 updates x train_freq 4 = 40 steps; SB3's default is 10,000)
    dqn_target_update: int = 10
    # "table": table 3.2's decaying epsilon, SB3's update every 4 steps; "authors": the
    # reference script as it runs (epsilon stays 0.9, one update per trial; see exploration.py)
    dqn_exploration: str = "table"
    max_kl: float = 0.01
    damping: float = 0.01
    trpo_line_search_shrink: float = 0.5  # reference `line_search`: step fractions 0.5^k
    gae_lambda: float = 0.95  # the reference scripts' "epsilon" in `estimate_advantages`
    max_grad_norm: float = 40.0  # reference A2C / PPO clip the policy gradient at norm 40
    ppo_minibatch: int = 512  # reference PPO ``optim_batch_size``
    ppo_epochs: int = 5  # reference PPO ``optim_epochs``
    ppo_clip: float = 0.2  # reference PPO ``clip_epsilon``
    # reference PPO ``lr_mult = max(1 - i_iter / num_training_iters, 0)``: learning rate (policy
    # and value) and clip range scaled by it, i_iter the iteration of the protocol part being
    # played (each protocol part starts again at factor 1); False: both constant (`IterationDecay`)
    ppo_linear_decay: bool = True
    # MAML as the reference script sets it up (`howwhy.studies.openlock.maml`)
    maml_inner_lr: float = 1e-3  # ``lr_pre_update``
    maml_support_steps: int = 2048  # ``pre_batch_size``: support steps per task
    maml_query_steps: int = 2048  # ``meta_batch_size``: query steps per task
    # per-algorithm SB3 constructor arguments, {"ppo": {"batch_size": 64}}: set through
    # `with_overrides` with keys "ppo.batch_size"; they win over the values built from the above
    sb3: dict = field(default_factory=dict)

    def __post_init__(self):
        """Check every value (see the class's Raises)."""
        for name, rule in _FIELD_RULES.items():
            object.__setattr__(self, name, rule.check(getattr(self, name), name))
        object.__setattr__(self, "hidden", _check_hidden(self.hidden))
        if self.dqn_exploration not in DQN_EXPLORATION:
            raise ValueError(
                f"dqn_exploration: {self.dqn_exploration!r} is not one of "
                f"{', '.join(DQN_EXPLORATION)}"
            )
        sb3 = {
            algo: {
                argument: _check_sb3_argument(algo, argument, value, f"{algo}.{argument}")
                for argument, value in _mapping(arguments, f"sb3.{algo}").items()
            }
            for algo, arguments in _mapping(self.sb3, "sb3").items()
        }
        object.__setattr__(self, "sb3", sb3)

    def with_overrides(self, **overrides: Any) -> Hyperparameters:
        """Return these parameters with ``overrides``.

        Parameters
        ----------
        **overrides
            Field names, or "ALGO.ARGUMENT" for an SB3 constructor argument of one algorithm
            (``"ppo.batch_size": 64``: SB3's minibatch).

        Returns
        -------
        Hyperparameters
            The new, checked parameters.

        Raises
        ------
        ValueError
            Naming the key, when it is unknown or its value invalid.
        """
        fields = set(asdict(self)) - {"sb3"}
        sb3 = {algo: dict(kwargs) for algo, kwargs in self.sb3.items()}
        flat = {}
        for key, value in overrides.items():
            algo, dot, argument = key.partition(".")
            if key == "sb3":
                for name, kwargs in _mapping(value, key).items():
                    sb3.setdefault(name, {}).update(_mapping(kwargs, f"sb3.{name}"))
            elif dot:
                sb3.setdefault(algo, {})[argument] = value
            elif key in fields:
                flat[key] = value
            else:
                raise ValueError(
                    f"unknown hyper-parameter {key!r} (known: {', '.join(sorted(fields))}, "
                    "or ALGO.ARGUMENT for an SB3 constructor argument, e.g. ppo.batch_size)"
                )
        return replace(self, **flat, sb3=sb3)


DQN_EXPLORATION = ("table", "authors")
# Arguments the protocol sets itself: overriding them would detach the agent from its env.
_RESERVED = {"self", "policy", "env", "seed", "verbose", "_init_setup_model"}
# Size bounds: memory grows with them (a rollout or replay buffer of that many steps, a layer of
# that width); each is 50-100x what table 3.2 uses, so a typo fails at once, not out of memory.
MAX_BATCH = 100_000
MAX_REPLAY = 1_000_000
MAX_WIDTH = 4096
MAX_LAYERS = 8


@dataclass(frozen=True)
class _Rule:
    """A number's type and range: ``kind`` int, float or bool (None: the SB3 annotation's)."""

    kind: type | None = float
    low: float | None = None
    high: float | None = None
    above: bool = False  # ``low`` itself refused: a rate of 0 learns nothing

    def check(self, value, key: str):
        """Return ``value`` as ``kind`` (ints as floats for float); a ValueError names ``key``."""
        if self.kind is bool:
            if not isinstance(value, bool):
                raise ValueError(f"hyper-parameter {key!r}: {value!r} is not true or false")
            return value
        if self.kind is int and not _is_integer(value):
            raise ValueError(f"hyper-parameter {key!r}: {value!r} is not a whole number")
        if self.kind is float:
            if not _is_number(value):
                raise ValueError(f"hyper-parameter {key!r}: {value!r} is not a number")
            value = float(value)
        if _is_number(value):
            self.check_range(value, key)
        return value

    def check_range(self, value, key: str) -> None:
        if not math.isfinite(value):
            raise ValueError(f"hyper-parameter {key!r}: {value!r} is not a finite number")
        if self.low is not None and (value <= self.low if self.above else value < self.low):
            bound = f"above {self.low:g}" if self.above else f"at least {self.low:g}"
            raise ValueError(f"hyper-parameter {key!r}: must be {bound}, got {value!r}")
        if self.high is not None and value > self.high:
            raise ValueError(
                f"hyper-parameter {key!r}: must be at most {self.high:g}, got {value!r}"
            )


def _mapping(value, key: str) -> dict:
    if not isinstance(value, dict):
        raise ValueError(f"hyper-parameter {key!r}: {value!r} is not a mapping")
    return value


def _is_integer(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


POSITIVE = _Rule(low=0, above=True)
NON_NEGATIVE = _Rule(low=0)
PROBABILITY = _Rule(low=0, high=1)
_FIELD_RULES = {
    "learning_rate": POSITIVE,
    "gamma": PROBABILITY,
    "batch_size": _Rule(int, 1, MAX_BATCH),
    "l2": NON_NEGATIVE,
    "replay_size": _Rule(int, 1, MAX_REPLAY),
    "epsilon_start": PROBABILITY,
    "epsilon_end": PROBABILITY,
    "epsilon_interval": POSITIVE,
    "learning_starts": _Rule(int, 0, MAX_REPLAY),
    "dqn_target_update": _Rule(int, 1, MAX_REPLAY),
    "max_kl": POSITIVE,
    "damping": NON_NEGATIVE,
    "trpo_line_search_shrink": _Rule(low=0, high=1, above=True),
    "gae_lambda": PROBABILITY,
    "max_grad_norm": POSITIVE,
    "ppo_minibatch": _Rule(int, 1, MAX_BATCH),
    "ppo_epochs": _Rule(int, 1, 1000),
    "ppo_clip": POSITIVE,
    "ppo_linear_decay": _Rule(bool),
    "maml_inner_lr": POSITIVE,
    "maml_support_steps": _Rule(int, 1, MAX_BATCH),
    "maml_query_steps": _Rule(int, 1, MAX_BATCH),
}
# Ranges of SB3 constructor arguments that SB3 itself leaves unchecked (out of range they train
# nothing, or wrongly); the types come from SB3's annotations, the rest from building the agent.
_SB3_RULES = {
    **dict.fromkeys(
        ("gamma", "gae_lambda", "tau", "exploration_fraction", "exploration_initial_eps",
         "exploration_final_eps", "line_search_shrinking_factor"),
        _Rule(None, 0, 1),
    ),
    **dict.fromkeys(
        ("learning_rate", "clip_range", "clip_range_vf", "max_grad_norm", "target_kl",
         "rms_prop_eps"),
        _Rule(None, 0, above=True),
    ),
    **dict.fromkeys(("cg_damping", "ent_coef", "vf_coef", "learning_starts"), _Rule(None, 0)),
    **dict.fromkeys(("n_steps", "batch_size"), _Rule(None, 1, MAX_BATCH)),
    "buffer_size": _Rule(None, 1, MAX_REPLAY),
    **dict.fromkeys(
        ("n_epochs", "target_update_interval", "cg_max_steps", "line_search_max_iter",
         "n_critic_updates", "sub_sampling_factor", "stats_window_size"),
        _Rule(None, 1),
    ),
}  # fmt: skip


def _check_hidden(hidden) -> tuple[int, ...]:
    if not (
        isinstance(hidden, (list, tuple))
        and 1 <= len(hidden) <= MAX_LAYERS
        and all(_is_integer(width) and 1 <= width <= MAX_WIDTH for width in hidden)
    ):
        raise ValueError(
            f"hyper-parameter 'hidden': {hidden!r} is not a list of 1 to {MAX_LAYERS} layer "
            f"widths, each a whole number from 1 to {MAX_WIDTH}"
        )
    return tuple(int(width) for width in hidden)


def sb3_class(algo: str):
    """Return the SB3 / sb3-contrib class that ``algo`` builds on.

    Parameters
    ----------
    algo : str
        dqn, dqn-per, a2c, ppo or trpo.

    Returns
    -------
    type
        The class.

    Raises
    ------
    ValueError
        When ``algo`` is unknown.
    """
    if algo in ("dqn", "dqn-per"):
        return DQN
    if algo == "a2c":
        return A2C
    if algo == "ppo":
        return PPO
    if algo == "trpo":
        return TRPO
    raise ValueError(f"unknown algorithm {algo!r} (choose from {', '.join(SB3_ALGORITHMS)})")


def _check_sb3_argument(algo: str, argument: str, value, key: str):
    """Check ``value`` for SB3 argument ``argument`` of ``algo``.

    Checked against SB3's annotation and `_SB3_RULES` (a list becomes a tuple where SB3 wants
    one, as JSON has no tuples).
    """
    if algo not in SB3_ALGORITHMS:
        raise ValueError(
            f"hyper-parameter {key!r}: {algo!r} is not an SB3 learner ({', '.join(SB3_ALGORITHMS)})"
        )
    parameters = inspect.signature(sb3_class(algo).__init__).parameters
    known = set(parameters) - _RESERVED
    if argument not in known:
        raise ValueError(
            f"hyper-parameter {key!r}: {argument!r} is not an argument of "
            f"{sb3_class(algo).__name__} ({', '.join(sorted(known))})"
        )
    _check_finite(value, key)
    annotation = parameters[argument].annotation
    value = _as_annotated(value, annotation)
    if not _fits(value, annotation):
        raise ValueError(
            f"hyper-parameter {key!r}: {value!r} is not {_describe(annotation)} "
            f"({sb3_class(algo).__name__}'s {argument})"
        )
    rule = _SB3_RULES.get(argument)
    if rule is not None and _is_number(value):
        rule.check_range(value, key)
    return value


def _check_finite(value, key: str) -> None:
    if _is_number(value) and not math.isfinite(value):
        raise ValueError(f"hyper-parameter {key!r}: {value!r} is not a finite number")
    items = value.values() if isinstance(value, dict) else value
    if isinstance(value, (dict, list, tuple)):
        for item in items:
            _check_finite(item, key)


def _union_members(annotation) -> tuple:
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return typing.get_args(annotation)
    return (annotation,)


def _as_annotated(value, annotation):
    """Turn a list into a tuple where the annotation takes a tuple and no list (``train_freq``)."""
    origins = [typing.get_origin(member) or member for member in _union_members(annotation)]
    if isinstance(value, list) and tuple in origins and list not in origins:
        return tuple(value)
    return value


def _fits(value, annotation) -> bool:
    """Tell whether ``value`` has an SB3 annotation's type (True where none is checkable)."""
    if annotation in (inspect.Parameter.empty, typing.Any):
        return True
    members = _union_members(annotation)
    if len(members) > 1:
        return any(_fits(value, member) for member in members)
    origin, arguments = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation is type(None):
        return value is None
    if annotation is bool:
        return isinstance(value, bool)
    if annotation is int:
        return _is_integer(value)
    if annotation is float:
        return _is_number(value)
    if origin is collections.abc.Callable:
        return callable(value) and not isinstance(value, type)
    if origin is type:
        return isinstance(value, type) and all(
            not isinstance(base, type) or issubclass(value, base) for base in arguments
        )
    if origin is tuple:
        return (
            isinstance(value, tuple)
            and len(value) == len(arguments)
            and all(_fits(item, member) for item, member in zip(value, arguments, strict=True))
        )
    if origin is not None:
        return isinstance(value, origin)  # dict[str, Any]: any mapping
    return not isinstance(annotation, type) or isinstance(value, annotation)


def _describe(annotation) -> str:
    names = {int: "a whole number", float: "a number", bool: "true or false", str: "text",
             type(None): "null", dict: "a JSON object", tuple: "a list"}  # fmt: skip
    described = []
    for member in _union_members(annotation):
        origin = typing.get_origin(member) or member
        if origin in (collections.abc.Callable, type):
            continue  # a schedule or a class: no --set value is one
        described.append(names.get(origin, getattr(origin, "__name__", str(origin))))
    return " or ".join(dict.fromkeys(described))


def _policy_kwargs(h: Hyperparameters, on_policy: bool) -> dict:
    arch = list(h.hidden)
    return {
        "net_arch": {"pi": arch, "vf": arch} if on_policy else arch,
        "activation_fn": nn.Tanh,
        "optimizer_class": torch.optim.Adam,
        # d/dw of l2 * sum(w^2); actor-critic policies get value-only groups in `_value_only_l2`
        "optimizer_kwargs": {"weight_decay": 0.0 if on_policy else 2 * h.l2},
    }


def value_parameters(policy) -> list[nn.Parameter]:
    """Return the value head's parameters of an SB3 actor-critic policy.

    Parameters
    ----------
    policy : stable_baselines3.common.policies.ActorCriticPolicy
        A policy with separate pi / vf networks.

    Returns
    -------
    list of torch.nn.Parameter
        The value network's and value head's parameters.
    """
    return [*policy.mlp_extractor.value_net.parameters(), *policy.value_net.parameters()]


def _value_only_l2(model, h: Hyperparameters) -> None:
    """Replace the actor-critic optimiser by Adam with L2 on the value network only."""
    policy = model.policy
    value_ids = {id(p) for p in value_parameters(policy)}
    groups = [
        {
            "params": [p for p in policy.parameters() if id(p) in value_ids],
            "weight_decay": 2 * h.l2,
        },
        {"params": [p for p in policy.parameters() if id(p) not in value_ids], "weight_decay": 0.0},
    ]
    policy.optimizer = torch.optim.Adam(groups, lr=h.learning_rate)


@dataclass
class IterationDecay:
    """The reference PPO's linear decay, driven by protocol iterations rather than SB3's progress.

    ``factor`` = max(1 - iteration / iterations, 0) (``lr_mult`` of the reference ``update_params``:
    1 in the first iteration, 1 / iterations in the last); the protocol sets ``iteration`` as
    trials are played (`rl_protocol`). SB3's own schedules run on ``progress_remaining``, the
    share left of a step budget that the protocol only bounds (an attempt ends early once a
    room is solved), so `DecayedValue` ignores it.

    Attributes
    ----------
    iterations : int
        The iterations the decay runs over, at least 1.
    iteration : int
        The iteration being played.

    Raises
    ------
    ValueError
        When ``iterations`` is below 1.
    """

    iterations: int
    iteration: int = 0

    def __post_init__(self):
        """Refuse fewer than one iteration."""
        if self.iterations < 1:
            raise ValueError(f"IterationDecay: iterations must be >= 1, got {self.iterations}")

    def factor(self) -> float:
        """Return max(1 - iteration / iterations, 0)."""
        return max(1.0 - self.iteration / self.iterations, 0.0)


@dataclass(frozen=True)
class DecayedValue:
    """An SB3 schedule (``progress_remaining -> value``): ``base`` x the decay's factor.

    Attributes
    ----------
    base : float
        The value at factor 1.
    decay : IterationDecay
        The decay whose factor scales it.
    """

    base: float
    decay: IterationDecay

    def __call__(self, progress_remaining: float) -> float:
        """Return ``base`` x the decay's factor; SB3's ``progress_remaining`` is ignored."""
        return self.base * self.decay.factor()


def iteration_decay(model, h: Hyperparameters, iterations: int) -> IterationDecay | None:
    """Make a PPO model's learning rate and clip range decay linearly over ``iterations``.

    The bases are the model's own values, so ``ppo.learning_rate`` / ``ppo.clip_range``
    overrides decay too. SB3 applies the rate to every parameter group of the optimiser at
    each ``train()``, as the reference scales both its policy and value optimisers.

    Parameters
    ----------
    model : stable_baselines3.common.base_class.BaseAlgorithm
        The SB3 model.
    h : Hyperparameters
        Its hyper-parameters (``h.ppo_linear_decay`` switches the decay).
    iterations : int
        The iterations the decay runs over.

    Returns
    -------
    IterationDecay or None
        The decay, whose ``iteration`` the protocol sets; None, and nothing changed, for
        other learners or when it is off.
    """
    if not (h.ppo_linear_decay and isinstance(model, PPO)):
        return None
    decay = IterationDecay(iterations)
    model.lr_schedule = DecayedValue(float(model.lr_schedule(1.0)), decay)
    model.clip_range = DecayedValue(float(model.clip_range(1.0)), decay)
    return decay


def make_agent(algo: str, env, seed: int, h: Hyperparameters = Hyperparameters()):
    """Build a fresh SB3 model of ``algo`` on ``env`` with table 3.2 hyper-parameters.

    The model logs nowhere: left to itself SB3 creates an empty ``SB3-<time>`` folder in the
    temp directory at every ``learn()`` call, even with verbose 0.

    Parameters
    ----------
    algo : str
        dqn, dqn-per, a2c, ppo or trpo.
    env : gymnasium.Env
        The environment.
    seed : int
        The model's seed.
    h : Hyperparameters
        The hyper-parameters.

    Returns
    -------
    stable_baselines3.common.base_class.BaseAlgorithm
        The model.

    Raises
    ------
    ValueError
        When ``algo`` is unknown.
    """
    model = _build(algo, env, seed, h)
    if algo in ("a2c", "ppo", "trpo"):
        _value_only_l2(model, h)
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def _build(algo: str, env, seed: int, h: Hyperparameters):
    common = {"learning_rate": h.learning_rate, "gamma": h.gamma, "seed": seed, "verbose": 0}
    cls = sb3_class(algo)
    if algo in ("dqn", "dqn-per"):
        cls = PrioritizedDQN if algo == "dqn-per" else EpsilonDQN
        kwargs = {
            "buffer_size": h.replay_size,
            "batch_size": h.batch_size,
            "learning_starts": h.learning_starts,
            "train_freq": 4,
            "epsilon_start": h.epsilon_start,
            "epsilon_end": h.epsilon_end,
            "epsilon_interval": h.epsilon_interval,
            "policy_kwargs": _policy_kwargs(h, on_policy=False),
        }
        kwargs["target_update_interval"] = h.dqn_target_update * kwargs["train_freq"]
        if h.dqn_exploration == "authors":
            # the reference script: epsilon never leaves 0.9 (its decay counter is never
            # advanced), greedy acting from the first step, and one update per trial, with
            # the target synced by the script (`exploration.TrialUpdates`); SB3 trains nothing
            kwargs |= {
                "epsilon_end": h.epsilon_start,
                "learning_starts": 0,
                "train_freq": (2**62, "step"),
                "target_update_interval": 2**62,
                "max_grad_norm": float("inf"),  # the reference update clips nothing
            }
    else:
        kwargs = {
            "n_steps": h.batch_size,
            "gae_lambda": h.gae_lambda,
            "policy_kwargs": _policy_kwargs(h, on_policy=True),
        }
        if algo in ("a2c", "ppo"):
            kwargs["max_grad_norm"] = h.max_grad_norm
        if algo == "ppo":
            kwargs |= {
                "batch_size": min(h.ppo_minibatch, h.batch_size),
                "n_epochs": h.ppo_epochs,
                "clip_range": h.ppo_clip,
            }
        if algo == "trpo":
            kwargs |= {
                "target_kl": h.max_kl,
                "cg_damping": h.damping,
                "line_search_shrinking_factor": h.trpo_line_search_shrink,
                "batch_size": min(128, h.batch_size),  # critic minibatch: sb3-contrib's
            }
    kwargs = {**common, **kwargs, **h.sb3.get(algo, {})}
    return cls("MlpPolicy", env, **kwargs)

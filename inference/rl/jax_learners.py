"""PPO, A2C and TRPO jitted whole: one compiled iteration (rollout + update), vmapped over agents.

The same learners as the SB3 path (`agents`) at the same settings: separate policy and value
networks (``hidden``, tanh; orthogonal initialisation with SB3's gains sqrt(2), 0.01 for the
policy head and 1 for the value head), ``batch_size`` env steps per update, GAE, the value loss
weighted 0.5 and no entropy bonus (SB3's defaults), Adam (eps 1e-8) with L2 ``l2`` on the value
network only (coupled weight decay 2 * l2, as torch's Adam adds it to the gradient).

- PPO: ``ppo_epochs`` epochs of shuffled minibatches of ``ppo_minibatch``, clip ``ppo_clip``,
  advantages normalised per minibatch, gradients clipped at global norm ``max_grad_norm``;
  with ``ppo_linear_decay`` the learning rate and clip scale by max(1 - i / iterations, 0),
  i the iteration of the trial in play (the reference script's ``lr_mult``).
- A2C: one step on the whole batch, advantages as they are, gradient norm clipped.
- TRPO (sb3-contrib's): advantages normalised, natural gradient of the surrogate by 15 steps
  of conjugate gradient on the KL's Hessian (damping ``damping``), step to KL ``max_kl`` and a
  line search shrinking by ``trpo_line_search_shrink`` up to 10 times (accepted when the KL
  stays below ``max_kl`` and the surrogate improves); then the critic: 10 epochs of
  minibatches of 128.

Each agent runs its own protocol (`jax_protocol`) and owns its own PRNG key, made from its
seed: agents in one batch never mix, so a result does not depend on which agents share the
batch. A rollout that the end of a protocol part interrupts is dropped without an update, and
the next part starts a fresh rollout with the same networks and optimiser state, as SB3's
``learn()`` does when the protocol stops it and ``set_env`` + ``learn()`` fine-tune.

Plain JAX for the networks (two small MLPs as nested tuples map one to one onto SB3's state
dict, `sb3_state_dict`, so a saved agent is an ordinary agent file) and optax for the optimiser.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

from howwhy.inference.rl import jax_protocol
from howwhy.inference.rl.names import JAX_ALGORITHMS

VALUE_COEFFICIENT = 0.5  # SB3's vf_coef (PPO, A2C)
CG_STEPS = 15  # sb3-contrib TRPO's cg_max_steps
CG_TOLERANCE = 1e-10
LINE_SEARCH_STEPS = 10
CRITIC_UPDATES = 10  # sb3-contrib TRPO's n_critic_updates
CRITIC_MINIBATCH = 128  # sb3-contrib TRPO's batch_size, as `agents` leaves it


@dataclass(frozen=True)
class Settings:
    """What one compiled iteration needs (hashable: a batch compiles once per settings).

    The fields are `agents.Hyperparameters`' of the same names (``line_search_shrink``:
    ``trpo_line_search_shrink``; ``ppo_minibatch`` at most ``batch_size``), plus the env's
    sizes.

    Attributes
    ----------
    algo : str
        ppo, a2c or trpo.
    observation_size : int
        The observation's length.
    actions : int
        The number of actions.
    hidden : tuple of int
        The networks' hidden widths.
    batch_size : int
        Env steps per update.
    learning_rate : float
        Adam's learning rate.
    gamma : float
        The discount factor.
    gae_lambda : float
        GAE lambda.
    l2 : float
        The L2 weight on the value network.
    max_grad_norm : float
        The global gradient-norm clip (PPO, A2C).
    ppo_minibatch : int
        PPO's minibatch.
    ppo_epochs : int
        PPO's epochs per update.
    ppo_clip : float
        PPO's clip range.
    ppo_linear_decay : bool
        Decay PPO's learning rate and clip linearly over the iterations.
    max_kl : float
        TRPO's KL bound.
    damping : float
        TRPO's damping.
    line_search_shrink : float
        TRPO's line-search factor.
    """

    algo: str
    observation_size: int
    actions: int
    hidden: tuple[int, ...]
    batch_size: int
    learning_rate: float
    gamma: float
    gae_lambda: float
    l2: float
    max_grad_norm: float
    ppo_minibatch: int
    ppo_epochs: int
    ppo_clip: float
    ppo_linear_decay: bool
    max_kl: float
    damping: float
    line_search_shrink: float

    @classmethod
    def from_hyperparameters(cls, algo: str, h, observation_size: int, actions: int) -> Settings:
        """Make the settings of ``algo`` from `agents.Hyperparameters` ``h``.

        Parameters
        ----------
        algo : str
            ppo, a2c or trpo.
        h : Hyperparameters
            The hyper-parameters.
        observation_size : int
            The observation's length.
        actions : int
            The number of actions.

        Returns
        -------
        Settings
            The settings.

        Raises
        ------
        ValueError
            When ``algo`` has no jitted learner, or ``h`` sets SB3 constructor arguments of
            ``algo`` (they have no meaning here: the message names them).
        """
        if algo not in JAX_ALGORITHMS:
            raise ValueError(f"algo: {algo!r} has no jitted learner ({', '.join(JAX_ALGORITHMS)})")
        given = [f"{algo}.{key}" for key in h.sb3.get(algo, {})]
        if given:
            raise ValueError(
                f"hyper-parameter {given[0]!r}: an SB3 constructor argument, with no meaning "
                "for the jax backend (set the Hyperparameters field, or use --backend sb3)"
            )
        return cls(
            algo,
            observation_size,
            actions,
            tuple(h.hidden),
            h.batch_size,
            h.learning_rate,
            h.gamma,
            h.gae_lambda,
            h.l2,
            h.max_grad_norm,
            min(h.ppo_minibatch, h.batch_size),
            h.ppo_epochs,
            h.ppo_clip,
            h.ppo_linear_decay,
            h.max_kl,
            h.damping,
            h.trpo_line_search_shrink,
        )


# ---- networks


def _mlp_init(key, sizes, head_gain):
    orthogonal = jax.nn.initializers.orthogonal
    keys = jax.random.split(key, len(sizes) - 1)
    layers = []
    for index, (k, n_in, n_out) in enumerate(zip(keys, sizes[:-1], sizes[1:], strict=True)):
        gain = head_gain if index == len(sizes) - 2 else math.sqrt(2)
        layers.append(
            (orthogonal(gain)(k, (n_in, n_out), jnp.float32), jnp.zeros(n_out, jnp.float32))
        )
    return tuple(layers)


def init_params(key, s: Settings) -> dict:
    """Initialise the policy ("actor") and value ("critic") networks.

    Parameters
    ----------
    key : jax.Array
        The PRNG key.
    s : Settings
        The sizes.

    Returns
    -------
    dict
        ``{"actor": layers, "critic": layers}``, each a tuple of (weight, bias) layers.
    """
    actor_key, critic_key = jax.random.split(key)
    sizes = (s.observation_size, *s.hidden)
    return {
        "actor": _mlp_init(actor_key, (*sizes, s.actions), 0.01),
        "critic": _mlp_init(critic_key, (*sizes, 1), 1.0),
    }


def _forward(layers, x):
    for weight, bias in layers[:-1]:
        x = jnp.tanh(x @ weight + bias)
    weight, bias = layers[-1]
    return x @ weight + bias


def logits(params, observation):
    """Return the policy's action logits.

    Parameters
    ----------
    params : dict
        The networks (``init_params``).
    observation : jax.Array
        One observation, or a batch.

    Returns
    -------
    jax.Array
        The logits, (..., actions).
    """
    return _forward(params["actor"], observation)


def value(params, observation):
    """Return the value network's estimate.

    Parameters
    ----------
    params : dict
        The networks (``init_params``).
    observation : jax.Array
        One observation, or a batch.

    Returns
    -------
    jax.Array
        The values, (...).
    """
    return _forward(params["critic"], observation)[..., 0]


def sb3_state_dict(params) -> dict[str, np.ndarray]:
    """Name the networks' arrays as SB3's ``MlpPolicy`` does (torch's (out, in) weights).

    Parameters
    ----------
    params : dict
        The networks (``init_params``).

    Returns
    -------
    dict of str to numpy.ndarray
        An SB3 policy state dict.
    """
    names = {}
    for network, extractor, head in (
        ("actor", "policy_net", "action_net"),
        ("critic", "value_net", "value_net"),
    ):
        layers = params[network]
        for index, (weight, bias) in enumerate(layers[:-1]):
            names[f"mlp_extractor.{extractor}.{2 * index}.weight"] = np.asarray(weight).T
            names[f"mlp_extractor.{extractor}.{2 * index}.bias"] = np.asarray(bias)
        names[f"{head}.weight"] = np.asarray(layers[-1][0]).T
        names[f"{head}.bias"] = np.asarray(layers[-1][1])
    return names


# ---- optimisers


def _value_l2(l2: float):
    return optax.masked(
        optax.add_decayed_weights(2 * l2),
        lambda params: {
            "actor": jax.tree.map(lambda _: False, params["actor"]),
            "critic": jax.tree.map(lambda _: True, params["critic"]),
        },
    )


def optimiser(s: Settings) -> optax.GradientTransformation:
    """Make Adam without its step size (the caller scales by the, maybe decayed, learning rate).

    Parameters
    ----------
    s : Settings
        The learner's settings (TRPO's Adam trains the critic only).

    Returns
    -------
    optax.GradientTransformation
        The optimiser.
    """
    if s.algo == "trpo":  # Adam trains the critic only: the policy moves by line search
        return optax.chain(optax.add_decayed_weights(2 * s.l2), optax.scale_by_adam(eps=1e-8))
    return optax.chain(
        optax.clip_by_global_norm(s.max_grad_norm), _value_l2(s.l2), optax.scale_by_adam(eps=1e-8)
    )


# ---- one agent


class Agent(NamedTuple):
    """One agent's learner and protocol state, a pytree that vmaps over agents.

    Attributes
    ----------
    params : Any
        The networks.
    opt_state : Any
        The optimiser's state.
    key : jax.Array
        The agent's PRNG key.
    env_state : Any
        The env state.
    schedule : Schedule
        The agent's protocol.
    observation : jax.Array
        The observation in play.
    episode_start : jax.Array
        Whether it opens an attempt.
    updates : jax.Array
        int32, updates made.
    """

    params: Any
    opt_state: Any
    key: jax.Array
    env_state: Any
    schedule: jax_protocol.Schedule
    observation: jax.Array
    episode_start: jax.Array
    updates: jax.Array  # int32, updates made


class Batch(NamedTuple):
    """One rollout, ``batch_size`` steps on the leading axis.

    Attributes
    ----------
    observation : jax.Array
        The observations.
    action : jax.Array
        The actions taken.
    log_prob : jax.Array
        Their log-probabilities under the rollout's policy.
    value : jax.Array
        The value estimates.
    reward : jax.Array
        The rewards.
    episode_start : jax.Array
        Whether each step opened an attempt.
    """

    observation: jax.Array
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array
    episode_start: jax.Array


def new_agent(s: Settings, env: jax_protocol.JaxEnv, config, schedule, seed: int) -> Agent:
    """Make a fresh agent at the start of its schedule.

    Parameters
    ----------
    s : Settings
        The learner's settings.
    env : JaxEnv
        The env.
    config : Any
        The agent's env settings.
    schedule : Schedule
        The agent's protocol (``jax_protocol.new_schedule``).
    seed : int
        The agent's seed, from which its PRNG key is made.

    Returns
    -------
    Agent
        The agent.
    """
    key = jax.random.key(seed)
    key, init_key = jax.random.split(key)
    params = init_params(init_key, s)
    trainable = params["critic"] if s.algo == "trpo" else params
    env_state = jax_protocol.begin(env, config, schedule)
    return Agent(
        params,
        optimiser(s).init(trainable),
        key,
        env_state,
        schedule,
        env.observe(env_state),
        jnp.bool_(True),
        jnp.int32(0),
    )


def _rollout(s: Settings, env, config, agent: Agent):
    """Play ``batch_size`` steps of the agent's policy.

    Values and log-probabilities are computed for the whole batch afterwards (the networks do
    not change within a rollout).
    """

    def one(carry: Agent, _):
        key, sample_key = jax.random.split(carry.key)
        observation = carry.observation
        action = jax.random.categorical(sample_key, logits(carry.params, observation))
        schedule, env_state, result = jax_protocol.schedule_step(
            env, config, carry.schedule, carry.env_state, action
        )
        step = (observation, action, result.reward, carry.episode_start)
        carry = carry._replace(
            key=key,
            schedule=schedule,
            env_state=env_state,
            observation=result.observation,
            episode_start=result.terminated,
        )
        return carry, step

    after, (observation, action, reward, episode_start) = jax.lax.scan(
        one, agent, None, length=s.batch_size
    )
    log_prob = _log_prob(agent.params, observation, action)
    batch = Batch(observation, action, log_prob, value(agent.params, observation), reward,
                  episode_start)  # fmt: skip
    return after, batch


def _advantages(s: Settings, batch: Batch, last_value, last_done):
    """SB3's GAE (`RolloutBuffer.compute_returns_and_advantage`): (advantages, returns)."""
    next_values = jnp.append(batch.value[1:], last_value)
    next_live = 1.0 - jnp.append(batch.episode_start[1:], last_done).astype(jnp.float32)
    delta = batch.reward + s.gamma * next_values * next_live - batch.value

    def back(gae, x):
        d, live = x
        gae = d + s.gamma * s.gae_lambda * live * gae
        return gae, gae

    _, advantages = jax.lax.scan(back, jnp.float32(0), (delta, next_live), reverse=True)
    return advantages, advantages + batch.value


def _normalised(advantages, weights):
    """Normalise: (a - mean) / (sd + 1e-8) over the weighted entries (torch's sd: n - 1).

    A single entry is left unchanged, as SB3 leaves it.
    """
    count = weights.sum()
    mean = (advantages * weights).sum() / count
    sd = jnp.sqrt(((advantages - mean) ** 2 * weights).sum() / jnp.maximum(count - 1, 1))
    return jnp.where(count > 1, (advantages - mean) / (sd + 1e-8), advantages)


def _log_prob(params, observation, action):
    return jnp.take_along_axis(
        jax.nn.log_softmax(logits(params, observation)), action[:, None], axis=1
    )[:, 0]


def _apply(s, params, opt_state, grads, learning_rate):
    updates, opt_state = optimiser(s).update(grads, opt_state, params)
    return jax.tree.map(lambda p, u: p - learning_rate * u, params, updates), opt_state


def _minibatches(key, n: int, size: int):
    """Shuffled indices in minibatches of ``size`` (the last one padded, weight 0)."""
    count = -(-n // size)
    order = jnp.concatenate([jax.random.permutation(key, n), jnp.zeros(count * size - n, int)])
    weights = (jnp.arange(count * size) < n).astype(jnp.float32)
    return order.reshape(count, size), weights.reshape(count, size)


def _ppo_update(s, params, opt_state, key, batch, advantages, returns, factor):
    learning_rate, clip = s.learning_rate * factor, s.ppo_clip * factor

    def loss(p, index, w):
        a = _normalised(advantages[index], w)
        ratio = jnp.exp(
            _log_prob(p, batch.observation[index], batch.action[index]) - batch.log_prob[index]
        )
        surrogate = jnp.minimum(a * ratio, a * jnp.clip(ratio, 1 - clip, 1 + clip))
        values = value(p, batch.observation[index])
        total = -surrogate + VALUE_COEFFICIENT * (returns[index] - values) ** 2
        return (total * w).sum() / w.sum()

    def minibatch(carry, x):
        p, o = carry
        grads = jax.grad(loss)(p, *x)
        return _apply(s, p, o, grads, learning_rate), None

    def epoch(carry, k):
        return jax.lax.scan(minibatch, carry, _minibatches(k, s.batch_size, s.ppo_minibatch))[
            0
        ], None

    keys = jax.random.split(key, s.ppo_epochs)
    return jax.lax.scan(epoch, (params, opt_state), keys)[0]


def _a2c_update(s, params, opt_state, batch, advantages, returns):
    def loss(p):
        policy = -(advantages * _log_prob(p, batch.observation, batch.action)).mean()
        values = value(p, batch.observation)
        return policy + VALUE_COEFFICIENT * ((returns - values) ** 2).mean()

    return _apply(s, params, opt_state, jax.grad(loss)(params), s.learning_rate)


def _categorical_kl(new_logits, old_logits):
    new, old = jax.nn.log_softmax(new_logits), jax.nn.log_softmax(old_logits)
    return (jnp.exp(new) * (new - old)).sum(-1).mean()


def _trpo_update(s, params, opt_state, key, batch, advantages, returns):
    cg_key, critic_key = jax.random.split(key)
    a = _normalised(advantages, jnp.ones_like(advantages))
    flat, unravel = ravel_pytree(params["actor"])
    old_logits = jax.lax.stop_gradient(logits(params, batch.observation))

    def actor(theta):
        return {"actor": unravel(theta)}

    def surrogate(theta):
        log_prob = _log_prob(actor(theta), batch.observation, batch.action)
        return (a * jnp.exp(log_prob - batch.log_prob)).mean()

    def kl(theta):
        return _categorical_kl(logits(actor(theta), batch.observation), old_logits)

    # the KL's Hessian at the current policy, linearised once for the 17 products below
    _, hessian = jax.linearize(jax.grad(kl), flat)

    def fisher(v):
        return hessian(v) + s.damping * v

    objective, gradient = jax.value_and_grad(surrogate)(flat)
    # sb3-contrib's conjugate gradient: x0 = 1e-4 N(0, 1), stop below the residual tolerance
    x = 1e-4 * jax.random.normal(cg_key, flat.shape, flat.dtype)
    residual = gradient - fisher(x)
    squared = residual @ residual

    def cg(i, carry):
        x, residual, direction, squared, done = carry
        product = fisher(direction)
        alpha = squared / (direction @ product)
        new_x = x + alpha * direction
        new_residual = residual - alpha * product
        new_squared = new_residual @ new_residual
        stop = done | (i == CG_STEPS - 1) | (new_squared < CG_TOLERANCE)
        new_direction = new_residual + new_squared / squared * direction
        keep = lambda old, new: jnp.where(done, old, new)  # noqa: E731
        return (
            keep(x, new_x),
            keep(residual, new_residual),
            keep(direction, new_direction),
            keep(squared, new_squared),
            stop,
        )

    start = (x, residual, residual, squared, squared < CG_TOLERANCE)
    direction = jax.lax.fori_loop(0, CG_STEPS, cg, start)[0]
    step = jnp.sqrt(2 * s.max_kl / (direction @ fisher(direction)))

    def search(carry):  # halve the step until the KL bound holds and the surrogate improves
        k, _ = carry
        theta = flat + s.line_search_shrink**k * step * direction
        return k + 1, (kl(theta) < s.max_kl) & (surrogate(theta) > objective)

    tries, accepted = jax.lax.while_loop(
        lambda carry: (carry[0] < LINE_SEARCH_STEPS) & ~carry[1], search, (0, jnp.bool_(False))
    )
    theta = jnp.where(accepted, flat + s.line_search_shrink ** (tries - 1) * step * direction, flat)
    params = {"actor": unravel(theta), "critic": params["critic"]}

    def critic_loss(critic, index, w):
        values = value({"critic": critic}, batch.observation[index])
        return (((returns[index] - values) ** 2) * w).sum() / w.sum()

    def minibatch(carry, x):
        critic, o = carry
        grads = jax.grad(critic_loss)(critic, *x)
        return _apply(s, critic, o, grads, s.learning_rate), None

    def epoch(carry, k):
        size = min(CRITIC_MINIBATCH, s.batch_size)
        return jax.lax.scan(minibatch, carry, _minibatches(k, s.batch_size, size))[0], None

    keys = jax.random.split(critic_key, CRITIC_UPDATES)
    critic, opt_state = jax.lax.scan(epoch, (params["critic"], opt_state), keys)[0]
    return {"actor": params["actor"], "critic": critic}, opt_state


def iterate(s: Settings, env: jax_protocol.JaxEnv, agent: Agent, config) -> Agent:
    """Run one iteration of one agent: a rollout of ``batch_size`` steps, then an update.

    The update is made when the protocol part did not end within the rollout; at a part's
    end the next part begins.

    Parameters
    ----------
    s : Settings
        The learner's settings.
    env : JaxEnv
        The env.
    agent : Agent
        The agent.
    config : Any
        The agent's env settings.

    Returns
    -------
    Agent
        The agent after the iteration (unchanged once its schedule is finished).
    """
    active = ~agent.schedule.finished
    after, batch = _rollout(s, env, config, agent)
    key, update_key = jax.random.split(after.key)
    complete = active & ~after.schedule.part_over
    advantages, returns = _advantages(
        s, batch, value(after.params, after.observation), after.episode_start
    )
    if s.algo == "ppo":
        iteration = jax_protocol.iteration(after.schedule)
        factor = jnp.maximum(1.0 - iteration / after.schedule.iterations, 0.0).astype(jnp.float32)
        factor = factor if s.ppo_linear_decay else jnp.float32(1)
        updated = _ppo_update(
            s, after.params, after.opt_state, update_key, batch, advantages, returns, factor
        )
    elif s.algo == "a2c":
        updated = _a2c_update(s, after.params, after.opt_state, batch, advantages, returns)
    else:
        updated = _trpo_update(
            s, after.params, after.opt_state, update_key, batch, advantages, returns
        )
    params, opt_state = jax_protocol.tree_where(complete, updated, (after.params, after.opt_state))
    moved = after.schedule.part_over
    schedule, env_state = jax_protocol.next_part(env, config, after.schedule, after.env_state)
    observation = jnp.where(moved, env.observe(env_state), after.observation)
    after = after._replace(
        params=params,
        opt_state=opt_state,
        key=key,
        schedule=schedule,
        env_state=env_state,
        observation=observation,
        episode_start=after.episode_start | moved,
        updates=after.updates + complete,
    )
    return jax_protocol.tree_where(active, after, agent)


# ---- many agents in lockstep


@dataclass(frozen=True)
class AgentSpec:
    """One agent of a lockstep batch.

    Attributes
    ----------
    seed : int
        The agent's seed.
    parts : list of list of int
        Its rooms per part (env room indices, in play order).
    iterations : int
        Iterations per part.
    config : Any
        Its env config (a pytree of numpy scalars).
    """

    seed: int
    parts: list[list[int]]
    iterations: int
    config: Any


# Agents step in lockstep LOCKSTEP_WIDTH at a time: one compiled iteration vmapped over that
# many slots, a finished agent's slot taken by the next agent waiting. The width is fixed
# because XLA's CPU kernels round differently at different vmap widths (measured: TRPO's
# weights differ by 1e-6 after two iterations at widths 1, 2, 8 and 64), while at one width
# an agent's numbers do not depend on its slot or on the other agents (tests/test_rl_jax.py):
# so a unit's result is the same whichever units share its batch, and however many there are.
LOCKSTEP_WIDTH = 8
MAX_PARTS = 2


def run_lockstep(
    s: Settings, env: jax_protocol.JaxEnv, agents: list[AgentSpec], on_iteration=None
) -> list[dict]:
    """Train ``agents``, each on its own protocol, `LOCKSTEP_WIDTH` at a time in lockstep.

    Training runs until every schedule is finished.

    Parameters
    ----------
    s : Settings
        The learner's settings.
    env : JaxEnv
        The env.
    agents : list of AgentSpec
        The agents.
    on_iteration : callable, optional
        ``on_iteration(trials)`` is called after each compiled iteration with the trials each
        agent has recorded so far.

    Returns
    -------
    list of dict
        Per agent: ``parts`` (each part's trial records, `jax_protocol.part_records`),
        ``env_steps``, ``updates`` and ``params`` (numpy).
    """
    max_rooms = max(len(p) for a in agents for p in a.parts)
    max_iterations = max(a.iterations for a in agents)

    def fresh(spec: AgentSpec):
        schedule = jax_protocol.new_schedule(
            spec.parts, spec.iterations, MAX_PARTS, max_rooms, max_iterations
        )
        return new_agent(s, env, spec.config, schedule, spec.seed), spec.config

    waiting = list(range(len(agents)))
    slots = [waiting.pop(0) if waiting else None for _ in range(LOCKSTEP_WIDTH)]
    # an empty slot replays a finished copy of the first agent: it computes, changes nothing
    idle = fresh(agents[0])
    idle = (idle[0]._replace(schedule=idle[0].schedule._replace(finished=np.bool_(True))), idle[1])
    states = [fresh(agents[i]) if i is not None else idle for i in slots]
    batch, configs = jax.tree.map(lambda *x: jnp.stack(x), *states)
    step = partial(_iterate_all, s, env)
    trials = np.zeros(len(agents), int)
    results: list[dict | None] = [None] * len(agents)
    while any(i is not None for i in slots):
        batch = step(batch, configs)
        finished = np.asarray(batch.schedule.finished)
        recorded = np.asarray((batch.schedule.attempts > 0).sum((1, 2)))
        for slot, index in enumerate(slots):
            if index is None:
                continue
            trials[index] = recorded[slot]
            if not finished[slot]:
                continue
            results[index] = _result(batch, slot, agents[index])
            slots[slot] = waiting.pop(0) if waiting else None
            if slots[slot] is not None:
                batch, configs = _into_slot((batch, configs), slot, fresh(agents[slots[slot]]))
        if on_iteration is not None:
            on_iteration(trials.copy())
    return results


def _result(batch: Agent, slot: int, spec: AgentSpec) -> dict:
    schedule, updates, params = jax.tree.map(
        lambda x: np.asarray(x[slot]), (batch.schedule, batch.updates, batch.params)
    )
    return {
        "parts": [jax_protocol.part_records(schedule, p) for p in range(len(spec.parts))],
        "env_steps": int(schedule.steps.sum()),
        "updates": int(updates),
        "params": params,
    }


@jax.jit
def _into_slot(batch, slot, one):
    return jax.tree.map(lambda b, x: b.at[slot].set(x), batch, one)


@partial(jax.jit, static_argnums=(0, 1))
def _iterate_all(s: Settings, env, batch: Agent, configs) -> Agent:
    return jax.vmap(partial(iterate, s, env))(batch, configs)

"""Online explanation choice: jitted HMM forward filter, expected score (eq. 4.8-4.11), eq. 4.7.

The forward filter is written by hand with ``jax.lax.scan`` (numpyro 0.22's infer_discrete
does not work with scan); its log marginal likelihood is checked in the tests against the
enumerated numpyro model ``howwhy.models.explanation.explanation_hmm``. Fitting the model to logged
sequences is MAP by SVI, either with TraceEnum_ELBO (funsor sums the utility state out) or,
by default, through the forward filter (the same density, much faster to compile).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
from jax.scipy.special import logsumexp
from numpyro.handlers import block
from numpyro.infer import SVI, Trace_ELBO, TraceEnum_ELBO
from numpyro.infer.autoguide import AutoDelta
from numpyro.infer.initialization import init_to_value
from numpyro.optim import Adam

from howwhy.models.explanation import (
    SCORES,
    UtilityHMM,
    UtilityHMMArrays,
    explanation_hmm,
    log_emission,
    log_transition,
    utility_prior,
)


@jax.jit
def _filter(initial, log_k, log_f, scores, length):
    """Normalised alpha_t (eq. 4.10) and log p(ss_{1:T}) for one sequence."""

    def step(carry, xs):
        log_alpha, log_z = carry
        t, log_k_t, log_f_t, score_t = xs
        predicted = jnp.where(
            t == 0, jnp.log(initial), logsumexp(log_alpha[:, None] + log_k_t, axis=0)
        )  # eq. 4.9
        joint = predicted + log_f_t[:, score_t]  # eq. 4.10 before normalising
        norm = logsumexp(joint)
        valid = t < length
        log_alpha = jnp.where(valid, joint - norm, log_alpha)
        return (log_alpha, log_z + jnp.where(valid, norm, 0.0)), log_alpha

    n_states = initial.shape[0]
    start = (jnp.full(n_states, -jnp.log(n_states)), 0.0)
    xs = (jnp.arange(scores.shape[0]), log_k, log_f, scores)
    (_, log_z), log_alphas = jax.lax.scan(step, start, xs)
    return log_alphas, log_z


def _sequence_arrays(params, attributes, common_mind):
    attributes = jnp.asarray(attributes, dtype=jnp.float32)
    previous = jnp.concatenate(
        [jnp.zeros_like(attributes[..., :1, :]), attributes[..., :-1, :]], -2
    )
    log_k = log_transition(params, previous, jnp.asarray(common_mind, dtype=jnp.float32))
    return log_k, log_emission(params, attributes)


def forward_filter(params: UtilityHMM, attributes, common_mind, scores, lengths=None):
    """Filter logged sequences: alpha_t and each log marginal likelihood (eq. 4.9-4.10).

    Parameters
    ----------
    params : UtilityHMM
        The HMM's parameters.
    attributes : array_like
        The explanation attributes shown at each step, shape (N, T, A).
    common_mind : array_like
        The common-mind value at each step, shape (N, T).
    scores : array_like of int
        The satisfaction scores minus 1 (0..4), shape (N, T).
    lengths : array_like of int, optional
        Each sequence's length, shape (N,); None: every sequence has length T.

    Returns
    -------
    alphas : numpy.ndarray
        p(v_t | ss_{1:t}), shape (N, T, V).
    log_likelihood : numpy.ndarray
        log p(ss_{1:T}) of each sequence, shape (N,).
    """
    scores = jnp.asarray(scores, dtype=jnp.int32)
    n, t_max = scores.shape
    lengths = jnp.full(n, t_max) if lengths is None else jnp.asarray(lengths)
    log_k, log_f = _sequence_arrays(params, attributes, common_mind)
    initial = jnp.asarray(params.initial, dtype=jnp.float32)
    log_alphas, log_z = jax.vmap(_filter, in_axes=(None, 0, 0, 0, 0))(
        initial, log_k, log_f, scores, lengths
    )
    return np.exp(np.asarray(log_alphas)), np.asarray(log_z)


class ExplanationChooser:
    """Algorithm 2: keeps alpha_t of one commander and picks each round's explanation (eq. 4.7).

    Parameters
    ----------
    params : UtilityHMM
        The HMM's parameters.
    candidates : array_like
        The candidate explanations' attribute vectors, shape (C, A).
    costs : array_like
        Each candidate's cost, shape (C,).
    cost_weight : float
        lambda_c of eq. 4.7.
    """

    def __init__(self, params: UtilityHMM, candidates, costs, cost_weight: float):
        self.params = params
        self.candidates = np.asarray(candidates, dtype=float)
        self.costs = np.asarray(costs, dtype=float)
        if self.costs.shape != (self.candidates.shape[0],):
            raise ValueError(f"need one cost per candidate, got {self.costs.shape}")
        self.cost_weight = cost_weight
        self.alpha = None  # p(v_{t-1} | history); None before the first score
        self.previous = np.zeros(self.candidates.shape[1])
        self._log_f = np.asarray(log_emission(params, jnp.asarray(self.candidates)))  # (C,V,S)

    def predicted_state(self, common_mind: float) -> np.ndarray:
        """Return p(v_t | ss_{1:t-1}, a^E_{1:t-1}, o_{1:t}) of eq. 4.9.

        Parameters
        ----------
        common_mind : float
            This round's common-mind value.

        Returns
        -------
        numpy.ndarray
            One probability per utility state.
        """
        if self.alpha is None:
            return np.asarray(self.params.initial)
        k = np.exp(np.asarray(log_transition(self.params, self.previous, common_mind)))
        return self.alpha @ k

    def expected_scores(self, common_mind: float) -> np.ndarray:
        """Return E[ss(a^E)] of eq. 4.8 / 4.11 for every candidate.

        Parameters
        ----------
        common_mind : float
            This round's common-mind value.

        Returns
        -------
        numpy.ndarray
            The expected satisfaction score of each candidate, shape (C,).
        """
        p_score = np.einsum("v,cvs->cs", self.predicted_state(common_mind), np.exp(self._log_f))
        return p_score @ np.asarray(SCORES, dtype=float)

    def choose(self, common_mind: float) -> int:
        """Choose this round's explanation: argmax of expected score minus lambda_c cost (eq. 4.7).

        Parameters
        ----------
        common_mind : float
            This round's common-mind value.

        Returns
        -------
        int
            The index of the chosen candidate.
        """
        return int(np.argmax(self.expected_scores(common_mind) - self.cost_weight * self.costs))

    def observe(self, index: int, score: int, common_mind: float) -> None:
        """Fold the commander's score of candidate ``index`` into alpha (eq. 4.10).

        Parameters
        ----------
        index : int
            The candidate that was shown.
        score : int
            The commander's satisfaction score ss, 1..5.
        common_mind : float
            This round's common-mind value.

        Raises
        ------
        ValueError
            When ``score`` is not one of 1..5.
        """
        if score not in SCORES:
            raise ValueError(f"satisfaction score must be one of {SCORES}, got {score!r}")
        joint = self.predicted_state(common_mind) * np.exp(self._log_f[index, :, score - 1])
        self.alpha = joint / joint.sum()
        self.previous = self.candidates[index]


def marginal_explanation_hmm(attributes, common_mind, scores, lengths):
    """Declare ``explanation_hmm`` with v summed out by the forward filter instead of by funsor.

    The same priors and the same density (the tests check the two marginals agree); it is
    one jitted function, where funsor's enumerated scan takes tens of seconds to compile.

    Parameters
    ----------
    attributes, common_mind, scores, lengths : array_like
        As for `forward_filter` (``lengths`` required).
    """
    p = utility_prior()
    log_z = _log_marginal(
        p.initial,
        p.transition,
        p.drift,
        p.weights,
        p.bias,
        p.cutpoints,
        attributes,
        common_mind,
        scores,
        lengths,
    )
    numpyro.factor("scores", log_z)


@jax.jit
def _log_marginal(initial, transition, drift, weights, bias, cutpoints, *data):
    attributes, common_mind, scores, lengths = data
    params = UtilityHMMArrays(initial, transition, drift, weights, bias, cutpoints)
    log_k, log_f = _sequence_arrays(params, attributes, common_mind)
    _, log_z = jax.vmap(_filter, in_axes=(None, 0, 0, 0, 0))(initial, log_k, log_f, scores, lengths)
    return log_z.sum()


def fit_utility_hmm(
    attributes,
    common_mind,
    scores,
    lengths,
    seed: int = 0,
    steps: int = 1500,
    enumerate_states: bool = False,
):
    """Fit the HMM parameters to logged sequences by MAP (SVI with an AutoDelta guide).

    Parameters
    ----------
    attributes, common_mind, scores, lengths : array_like
        As for `forward_filter` (``lengths`` required).
    seed : int
        Seed of the SVI key and of the starting point.
    steps : int
        SVI steps (Adam, learning rate 0.05).
    enumerate_states : bool
        Fit ``howwhy.models.explanation.explanation_hmm`` with TraceEnum_ELBO (funsor sums v
        out); the default fits the same density through the forward filter, which compiles
        far faster.

    Returns
    -------
    params : UtilityHMM
        The MAP parameters.
    loss : float
        The final loss, the negative log joint at the MAP.
    """
    data = (
        jnp.asarray(attributes, dtype=jnp.float32),
        jnp.asarray(common_mind, dtype=jnp.float32),
        jnp.asarray(scores, dtype=jnp.int32),
        jnp.asarray(lengths),
    )
    if enumerate_states:
        model, elbo = explanation_hmm, TraceEnum_ELBO()
        guided = block(explanation_hmm, hide=["utility"])
    else:
        model, elbo = marginal_explanation_hmm, Trace_ELBO()
        guided = marginal_explanation_hmm
    guide = AutoDelta(guided, init_loc_fn=init_to_value(values=_start(seed)))
    svi = SVI(model, guide, Adam(0.05), elbo)
    result = svi.run(jax.random.PRNGKey(seed), steps, *data, progress_bar=False)
    median = guide.median(result.params)
    cut_base, gaps = median["cut_base"], median["cut_gaps"]
    fitted = UtilityHMM(
        initial=np.asarray(median["initial"], dtype=float),
        transition=np.asarray(median["transition"], dtype=float),
        drift=np.asarray(median["drift"], dtype=float),
        weights=np.asarray(median["weights"], dtype=float),
        bias=np.asarray(median["bias"], dtype=float),
        cutpoints=np.asarray(jnp.concatenate([cut_base[None], cut_base + jnp.cumsum(gaps)])),
    )
    return fitted, float(result.losses[-1])


def _start(seed: int) -> dict:
    """Return the MAP search's starting point: sticky, uniform, random slot weights.

    The weights break the symmetry between utility states (drawn with numpy: no eager JAX
    sampling to compile).
    """
    rng = np.random.default_rng(seed)
    v, a = UtilityHMMArrays.shape()
    return {
        "initial": jnp.full(v, 1.0 / v),
        "transition": jnp.asarray(
            np.full((v, v), 0.3 / (v - 1)) + (0.7 - 0.3 / (v - 1)) * np.eye(v)
        ),
        "drift": jnp.zeros((2, v)),
        "weights": jnp.asarray(0.5 * rng.normal(size=(v, a))),
        "bias": jnp.zeros(v),
        "cut_base": jnp.asarray(-1.5),
        "cut_gaps": jnp.ones(len(SCORES) - 2),
    }

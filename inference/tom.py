"""Theory-of-mind value alignment: expected fluents, level-1/level-2 updates, proposals.

Implements section 4.2 of the dissertation with numpy on the enumerated joint plan space:
the Monte Carlo fluent expectation (eq. 4.1), the Boltzmann policy (eq. 4.2), the closed-form
gradient of the feedback log-likelihood (eq. 4.4) with projected gradient ascent, the
cooperative level-2 update (eq. 4.5-4.6) and proposal generation by expected belief change
(section 4.2.2.3). The same quantities are declared in numpyro in ``howwhy.models.scout``; the tests
check this closed form against ``jax.grad`` of that model's log density.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from howwhy.models.scout import BETA_1, PROBABILITY_FLOOR


@dataclass(frozen=True)
class ToMConfig:
    """Constants of the belief update the text leaves open; every one is a choice.

    ``eta0`` / ``sqrt(t)`` is the learning rate eta_t; ``beta2`` the softmin sharpness of the
    cooperative-commander model (eq. 4.5); ``threshold`` the expected belief change a plan
    must exceed to be proposed; ``floor`` keeps every weight of thetabar positive.
    """

    beta1: float = BETA_1
    beta2: float = 10.0
    eta0: float = 0.02
    threshold: float = 0.01
    floor: float = 1e-3
    level: int = 2

    def __post_init__(self):
        """Refuse a level other than 1 or 2 and negative constants."""
        if self.level not in (1, 2):
            raise ValueError(f"ToMConfig.level must be 1 or 2, got {self.level}")
        for name in ("beta1", "beta2", "eta0", "threshold"):
            if getattr(self, name) < 0:
                raise ValueError(f"ToMConfig.{name} must be >= 0, got {getattr(self, name)}")

    def learning_rate(self, t: int) -> float:
        """Return eta_t = ``eta0`` / sqrt(t) for round ``t`` (rounds from 1)."""
        return self.eta0 / np.sqrt(max(t, 1))


def monte_carlo_fluents(sample_fluents: Callable[[], np.ndarray], n_samples: int) -> np.ndarray:
    """Estimate fbar(tau) of eq. 4.1: the mean of f(tau, s_n) over draws s_n ~ b(s).

    Parameters
    ----------
    sample_fluents : callable
        Returns f(tau, s) for all plans on one fresh state sample, shape (P, F).
    n_samples : int
        How many state samples to average, at least 1.

    Returns
    -------
    numpy.ndarray
        fbar, shape (P, F).
    """
    if n_samples < 1:
        raise ValueError(f"monte_carlo_fluents: n_samples must be at least 1, got {n_samples}")
    return np.mean([sample_fluents() for _ in range(n_samples)], axis=0)


def plan_probabilities(theta: np.ndarray, fbar: np.ndarray, beta1: float = BETA_1) -> np.ndarray:
    """Return p(tau; thetabar) of eq. 4.2 over the P plans.

    Parameters
    ----------
    theta : numpy.ndarray
        thetabar, shape (F,).
    fbar : numpy.ndarray
        Expected fluents of every plan, shape (P, F).
    beta1 : float
        Boltzmann rationality beta_1.

    Returns
    -------
    numpy.ndarray
        One probability per plan, shape (P,).
    """
    logits = beta1 * fbar @ theta
    weights = np.exp(logits - logits.max())
    return weights / weights.sum()


def all_feedbacks(n_scouts: int) -> np.ndarray:
    """Return every feedback message m^H(fb) in {0, 1}^K.

    Parameters
    ----------
    n_scouts : int
        K.

    Returns
    -------
    numpy.ndarray
        Shape (2^K, K), the first scout the most significant digit.
    """
    return np.array(list(itertools.product((0, 1), repeat=n_scouts)), dtype=float)


def conditional_fluents(theta, fbar, plans, beta1: float = BETA_1):
    """Return the pieces of eq. 4.4 for every scout i and sub-goal g.

    Parameters
    ----------
    theta : numpy.ndarray
        thetabar, the scouts' belief about the commander's values, shape (F,).
    fbar : numpy.ndarray
        Expected fluents of every plan (eq. 4.1), shape (P, F).
    plans : numpy.ndarray of int
        The joint plans, shape (P, K): each scout's sub-goal.
    beta1 : float
        Boltzmann rationality beta_1.

    Returns
    -------
    marginal : numpy.ndarray
        marginal[i, g] = p(tau_i = g), clipped away from 0 and 1, shape (K, G).
    inside, outside : numpy.ndarray
        The expected fluents over the plans with / without tau_i = g, shape (K, G, F).
    mean : numpy.ndarray
        The expected fluents E_{tau ~ p}[fbar(tau)], shape (F,).
    """
    p = plan_probabilities(theta, fbar, beta1)
    n_subgoals = int(plans.max()) + 1
    member = plans[:, :, None] == np.arange(n_subgoals)  # (P, K, G)
    marginal = np.einsum("p,pkg->kg", p, member)
    weighted = np.einsum("p,pkg,pf->kgf", p, member, fbar)
    mean = p @ fbar
    inside = weighted / np.maximum(marginal, 1e-300)[..., None]
    rest = np.maximum(1.0 - marginal, 1e-300)[..., None]
    outside = (mean[None, None, :] - weighted) / rest
    return np.clip(marginal, PROBABILITY_FLOOR, 1 - PROBABILITY_FLOOR), inside, outside, mean


def feedback_gradients(theta, fbar, plans, proposals, feedbacks, beta1: float = BETA_1):
    """Return g(m) = d log p(m | tau; thetabar) / d thetabar of eq. 4.4, in closed form.

    g(m) = beta_1 sum_i [accept_i E(f | tau_i in tau) + reject_i E(f | tau_i not in tau) - E(f)].

    Parameters
    ----------
    theta : numpy.ndarray
        thetabar, the scouts' belief about the commander's values, shape (F,).
    fbar : numpy.ndarray
        Expected fluents of every plan (eq. 4.1), shape (P, F).
    plans : numpy.ndarray of int
        The joint plans, shape (P, K): each scout's sub-goal.
    proposals : numpy.ndarray of int
        Joint proposals, shape (N, K).
    feedbacks : numpy.ndarray
        Messages, 1 accept and 0 reject, shape (M, K).
    beta1 : float
        Boltzmann rationality beta_1.

    Returns
    -------
    numpy.ndarray
        The gradient for every proposal and message, shape (N, M, F).
    """
    _, inside, outside, mean = conditional_fluents(theta, fbar, plans, beta1)
    scouts = np.arange(plans.shape[1])
    chosen_in = inside[scouts, proposals]  # (N, K, F)
    chosen_out = outside[scouts, proposals]
    accept = feedbacks[None, :, :, None]  # (1, M, K, 1)
    terms = accept * chosen_in[:, None] + (1 - accept) * chosen_out[:, None] - mean
    return beta1 * terms.sum(axis=2)


def feedback_probabilities(theta, fbar, plans, proposals, feedbacks, beta1: float = BETA_1):
    """Return p(m | tau; thetabar) of eq. 4.3 for every proposal and message.

    Parameters
    ----------
    theta : numpy.ndarray
        thetabar, the scouts' belief about the commander's values, shape (F,).
    fbar : numpy.ndarray
        Expected fluents of every plan (eq. 4.1), shape (P, F).
    plans : numpy.ndarray of int
        The joint plans, shape (P, K): each scout's sub-goal.
    proposals : numpy.ndarray of int
        Joint proposals, shape (N, K).
    feedbacks : numpy.ndarray
        Messages, 1 accept and 0 reject, shape (M, K).
    beta1 : float
        Boltzmann rationality beta_1.

    Returns
    -------
    numpy.ndarray
        Shape (N, M).
    """
    marginal, _, _, _ = conditional_fluents(theta, fbar, plans, beta1)
    p = marginal[np.arange(plans.shape[1]), proposals]  # (N, K)
    accept = feedbacks[None]
    return np.prod(np.where(accept == 1, p[:, None], 1 - p[:, None]), axis=2)


def project_to_simplex(v: np.ndarray, floor: float = 0.0) -> np.ndarray:
    """Project ``v`` onto {theta >= floor, sum theta = 1} (Euclidean).

    Parameters
    ----------
    v : numpy.ndarray
        Points, shape (..., F).
    floor : float
        The smallest weight allowed; ``floor * F`` must stay below 1.

    Returns
    -------
    numpy.ndarray
        The projections, the shape of ``v``.

    Raises
    ------
    ValueError
        When ``floor`` leaves no room on the simplex.
    """
    v = np.asarray(v, dtype=float)
    n = v.shape[-1]
    if floor * n >= 1:
        raise ValueError(f"project_to_simplex: floor {floor} too large for {n} weights")
    scale = 1.0 - floor * n
    u = (v - floor) / scale
    ordered = -np.sort(-u, axis=-1)
    cumulative = np.cumsum(ordered, axis=-1) - 1.0
    index = np.arange(1, n + 1)
    support = ordered - cumulative / index > 0
    rho = n - 1 - np.argmax(support[..., ::-1], axis=-1)
    shift = np.take_along_axis(cumulative, rho[..., None], axis=-1) / (rho[..., None] + 1)
    return floor + scale * np.maximum(u - shift, 0.0)


def updated_beliefs(theta, fbar, plans, proposals, feedbacks, t: int, config: ToMConfig):
    """Return thetabar^{t+1} for every proposal and message: eq. 4.4 (level 1) or 4.6.

    Level 2 approximates theta* by the level-1 step, weighs every alternative message by the
    softmin q of eq. 4.5 and adds 2 beta_2 eta_t^2 (g(m) - E_q[g]) before projecting.

    Parameters
    ----------
    theta : numpy.ndarray
        thetabar, the scouts' belief about the commander's values, shape (F,).
    fbar : numpy.ndarray
        Expected fluents of every plan (eq. 4.1), shape (P, F).
    plans : numpy.ndarray of int
        The joint plans, shape (P, K): each scout's sub-goal.
    proposals : numpy.ndarray of int
        Joint proposals, shape (N, K).
    feedbacks : numpy.ndarray
        Messages, 1 accept and 0 reject, shape (M, K).
    t : int
        The round (from 1), for the learning rate eta_t.
    config : ToMConfig
        The update's constants and level.

    Returns
    -------
    numpy.ndarray
        The updated beliefs, shape (N, M, F).
    """
    eta = config.learning_rate(t)
    messages = all_feedbacks(plans.shape[1])
    g_all = feedback_gradients(theta, fbar, plans, proposals, messages, config.beta1)  # (N,A,F)
    index = _message_index(feedbacks)
    g = g_all[:, index]  # (N, M, F)
    step = theta + eta * g
    if config.level == 1:
        return project_to_simplex(step, config.floor)
    # eq. 4.5 with theta* ~ thetabar + eta g(m): distance of every alternative's update to it.
    alternatives = theta + eta * g_all  # (N, A, F)
    distance = ((alternatives[:, None, :, :] - step[:, :, None, :]) ** 2).sum(-1)  # (N, M, A)
    logits = -config.beta2 * distance
    q = np.exp(logits - logits.max(-1, keepdims=True))
    q /= q.sum(-1, keepdims=True)
    expected_g = np.einsum("nma,naf->nmf", q, g_all)
    return project_to_simplex(step + 2 * config.beta2 * eta**2 * (g - expected_g), config.floor)


def _message_index(feedbacks: np.ndarray) -> np.ndarray:
    """Row of each message in ``all_feedbacks`` (binary number, first scout most significant)."""
    feedbacks = np.asarray(feedbacks)
    bad = ~np.isin(feedbacks, (0, 1))
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise ValueError(f"feedback {row}: scout {col + 1} answer {feedbacks[row, col]} not 0/1")
    weights = 2 ** np.arange(feedbacks.shape[-1])[::-1]
    return (feedbacks.astype(int) * weights).sum(-1)


def belief_update(theta, fbar, plans, proposal, feedback, t: int, config: ToMConfig):
    """Update thetabar by the commander's feedback on one proposal (BU_2, eq. 4.6; BU_1 at level 1).

    Parameters
    ----------
    theta : numpy.ndarray
        thetabar, the scouts' belief about the commander's values, shape (F,).
    fbar : numpy.ndarray
        Expected fluents of every plan (eq. 4.1), shape (P, F).
    plans : numpy.ndarray of int
        The joint plans, shape (P, K): each scout's sub-goal.
    proposal : array_like of int
        The proposed sub-goal of each scout, shape (K,).
    feedback : array_like
        The commander's answer to each scout, 1 accept and 0 reject, shape (K,).
    t : int
        The round (from 1).
    config : ToMConfig
        The update's constants and level.

    Returns
    -------
    numpy.ndarray
        The new thetabar, shape (F,).
    """
    proposal = np.asarray(proposal, dtype=np.intp)[None]
    feedback = np.asarray(feedback, dtype=float)[None]
    return updated_beliefs(theta, fbar, plans, proposal, feedback, t, config)[0, 0]


def expected_belief_change(theta, fbar, plans, t: int, config: ToMConfig) -> np.ndarray:
    """Return delta(tau, thetabar) = E_{m ~ p(m | tau)} ||thetabar'_m - thetabar||_2 per plan.

    Parameters
    ----------
    theta : numpy.ndarray
        thetabar, the scouts' belief about the commander's values, shape (F,).
    fbar : numpy.ndarray
        Expected fluents of every plan (eq. 4.1), shape (P, F).
    plans : numpy.ndarray of int
        The joint plans, shape (P, K): each scout's sub-goal.
    t : int
        The round (from 1).
    config : ToMConfig
        The update's constants and level.

    Returns
    -------
    numpy.ndarray
        The expected belief change of proposing each plan, shape (P,).
    """
    messages = all_feedbacks(plans.shape[1])
    updated = updated_beliefs(theta, fbar, plans, plans, messages, t, config)  # (P, M, F)
    change = np.linalg.norm(updated - theta, axis=-1)
    weights = feedback_probabilities(theta, fbar, plans, plans, messages, config.beta1)
    return (weights * change).sum(-1)


def choose_proposal(theta, fbar, plans, t: int, config: ToMConfig):
    """Choose the plan with the largest expected belief change (section 4.2.2.3).

    Parameters
    ----------
    theta : numpy.ndarray
        thetabar, the scouts' belief about the commander's values, shape (F,).
    fbar : numpy.ndarray
        Expected fluents of every plan (eq. 4.1), shape (P, F).
    plans : numpy.ndarray of int
        The joint plans, shape (P, K): each scout's sub-goal.
    t : int
        The round (from 1).
    config : ToMConfig
        The update's constants, ``threshold`` included.

    Returns
    -------
    plan : int or None
        The index of the chosen plan, or None when even the largest change stays under
        ``config.threshold``.
    delta : numpy.ndarray
        Every plan's expected belief change (`expected_belief_change`).
    """
    delta = expected_belief_change(theta, fbar, plans, t, config)
    best = int(np.argmax(delta))
    return (best if delta[best] > config.threshold else None), delta


def clause_weights(theta, fbar, plans, proposal, beta1: float = BETA_1) -> np.ndarray:
    """Return the linear map behind an explanation's fluent clause: row i averages the plans.

    A clause states scout i's gain inside[i, g] - outside[i, g] of eq. 4.4 for its proposed
    sub-goal g: the plan fluents averaged with weights p(tau) / p(tau_i = g) over the plans
    with tau_i = g, minus the same over the plans without. ``clause_weights(...) @ fbar`` is
    that gain, so a stated clause is a linear observation of the plans' fluents.

    Parameters
    ----------
    theta : numpy.ndarray
        thetabar, the scouts' belief about the commander's values, shape (F,).
    fbar : numpy.ndarray
        Expected fluents of every plan (eq. 4.1), shape (P, F).
    plans : numpy.ndarray of int
        The joint plans, shape (P, K): each scout's sub-goal.
    proposal : array_like of int
        The proposed sub-goal of each scout, shape (K,).
    beta1 : float
        Boltzmann rationality beta_1.

    Returns
    -------
    numpy.ndarray
        Shape (K, P).
    """
    p = plan_probabilities(theta, fbar, beta1)
    member = plans == np.asarray(proposal)[None, :]  # (P, K)
    marginal = p @ member  # (K,)
    inside = (p[:, None] * member) / np.maximum(marginal, 1e-300)
    outside = (p[:, None] * ~member) / np.maximum(1.0 - marginal, 1e-300)
    return (inside - outside).T


def linear_gaussian_posterior(mean, variance, weights, observed, noise_variance):
    """Update x ~ N(mean, diag(variance)) by y = weights @ x + e, e ~ N(0, diag(r)) (conjugate).

    The posterior mean is m + S A^T (A S A^T + R)^-1 (y - A m) and its covariance
    S - S A^T (A S A^T + R)^-1 A S, with S = diag(variance); with no observation (N = 0) the
    posterior is the prior.

    Parameters
    ----------
    mean, variance : array_like
        The prior's mean and variances, shape (P,).
    weights : array_like
        The observation map A, shape (N, P).
    observed : array_like
        y, shape (N,).
    noise_variance : array_like
        The diagonal of R, shape (N,).

    Returns
    -------
    mean : numpy.ndarray
        The posterior mean, shape (P,).
    covariance : numpy.ndarray
        The posterior covariance, shape (P, P).
    """
    mean, variance = np.asarray(mean, float), np.asarray(variance, float)
    weights = np.atleast_2d(np.asarray(weights, float))
    if weights.size == 0:
        return mean.copy(), np.diag(variance)
    gain = _kalman_gain(variance, weights, np.asarray(noise_variance, float))
    posterior_mean = mean + gain @ (np.asarray(observed, float) - weights @ mean)
    covariance = np.diag(variance) - gain @ (weights * variance)
    return posterior_mean, covariance


def linear_gaussian_draws(mean, variance, weights, observed, noise_variance, rng, n_draws: int):
    """Draw samples from `linear_gaussian_posterior`'s posterior.

    Matheron's rule (a prior draw corrected by the gain times the residual of a simulated
    observation) needs no P x P factorisation.

    Parameters
    ----------
    mean, variance, weights, observed, noise_variance : array_like
        As for `linear_gaussian_posterior`.
    rng : numpy.random.Generator
        The source of the draws.
    n_draws : int
        How many samples.

    Returns
    -------
    numpy.ndarray
        Shape (n_draws, P).
    """
    mean, variance = np.asarray(mean, float), np.asarray(variance, float)
    prior = mean + rng.normal(size=(n_draws, mean.size)) * np.sqrt(variance)
    weights = np.atleast_2d(np.asarray(weights, float))
    if weights.size == 0:
        return prior
    noise_variance = np.asarray(noise_variance, float)
    gain = _kalman_gain(variance, weights, noise_variance)
    simulated = prior @ weights.T + rng.normal(size=(n_draws, len(noise_variance))) * np.sqrt(
        noise_variance
    )
    return prior + (np.asarray(observed, float) - simulated) @ gain.T


def _kalman_gain(variance, weights, noise_variance) -> np.ndarray:
    """S A^T (A S A^T + R)^-1 for S = diag(variance): (P, N)."""
    covariance = (weights * variance) @ weights.T + np.diag(noise_variance)
    return np.linalg.solve(covariance, weights * variance).T


def simplex_grid(n_fluents: int, resolution: int) -> np.ndarray:
    """Return every point of the simplex whose coordinates are multiples of 1 / ``resolution``.

    Parameters
    ----------
    n_fluents : int
        F, the simplex's dimension plus one.
    resolution : int
        r, at least 1.

    Returns
    -------
    numpy.ndarray
        Shape (C(r + F - 1, F - 1), F).
    """
    if resolution < 1:
        raise ValueError(f"simplex_grid: resolution must be at least 1, got {resolution}")
    points = [
        c
        for c in itertools.product(range(resolution + 1), repeat=n_fluents - 1)
        if sum(c) <= resolution
    ]
    points = np.array(points, dtype=float)
    return np.column_stack([points, resolution - points.sum(1)]) / resolution


class GridPosterior:
    """The posterior over theta given all feedback so far, exact on a simplex grid.

    Eq. 4.3's likelihood under the flat Dirichlet prior of ``howwhy.models.scout.value_model``
    (the density NUTS samples), evaluated at every point of ``simplex_grid(4, resolution)``
    and summed over them (quadrature; resolution 30 gives 5456 points, spacing 0.033). It is
    the ``--update posterior`` variant of the scouts: thetabar is the posterior mean instead of
    the projected-gradient step of eq. 4.4 / 4.6, and proposals maximise the expected change of
    that mean over the posterior-predictive messages (section 4.2.2.3 with BU replaced).

    Parameters
    ----------
    n_fluents : int
        F, the number of fluents theta weighs.
    resolution : int
        The grid's spacing is 1 / ``resolution``.
    beta1 : float
        Boltzmann rationality beta_1.
    """

    # Relative weight under which a grid point is left out of ``expected_change``, and the
    # most points it sums over.
    PRUNE = 1e-9
    MAX_POINTS = 500

    def __init__(self, n_fluents: int = 4, resolution: int = 30, beta1: float = BETA_1):
        self.grid = simplex_grid(n_fluents, resolution)
        self.log_weights = np.zeros(len(self.grid))
        self.beta1 = beta1

    def weights(self) -> np.ndarray:
        """Return the posterior's normalised weight at each grid point."""
        w = np.exp(self.log_weights - self.log_weights.max())
        return w / w.sum()

    def mean(self) -> np.ndarray:
        """Return the posterior mean of theta, shape (F,)."""
        return self.weights() @ self.grid

    def _chosen_marginals(self, fbar, plans, proposals, grid=None) -> np.ndarray:
        """Return p(tau_i = proposal_i; theta) at every grid point (or at ``grid``): (G, N, K).

        Clipped as eq. 4.3's.
        """
        logits = self.beta1 * (self.grid if grid is None else grid) @ fbar.T  # (G, P)
        p = np.exp(logits - logits.max(1, keepdims=True))
        p /= p.sum(1, keepdims=True)
        n_scouts = plans.shape[1]
        n_subgoals = int(plans.max()) + 1
        member = (plans[:, :, None] == np.arange(n_subgoals)).reshape(len(plans), -1)
        marginal = (p @ member).reshape(len(p), n_scouts, n_subgoals)  # (G, K, S)
        chosen = marginal[:, np.arange(n_scouts), np.asarray(proposals)]  # (G, N, K)
        return np.clip(chosen, PROBABILITY_FLOOR, 1 - PROBABILITY_FLOOR)

    def _support(self) -> tuple[np.ndarray, np.ndarray]:
        """(points, weights) standing for the posterior in ``expected_change``."""
        weights = self.weights()
        keep = weights >= self.PRUNE * weights.max()
        grid, weights = self.grid[keep], weights[keep] / weights[keep].sum()
        if len(grid) <= self.MAX_POINTS:
            return grid, weights
        positions = (np.arange(self.MAX_POINTS) + 0.5) / self.MAX_POINTS
        chosen = np.minimum(np.searchsorted(np.cumsum(weights), positions), len(grid) - 1)
        index, counts = np.unique(chosen, return_counts=True)
        return grid[index], counts / self.MAX_POINTS

    def observe(self, fbar, plans, proposal, feedback) -> None:
        """Multiply in one round's p(m | tau; theta) (eq. 4.3).

        Parameters
        ----------
        fbar : numpy.ndarray
            Expected fluents of every plan, shape (P, F).
        plans : numpy.ndarray of int
            The joint plans, shape (P, K).
        proposal : array_like of int
            The proposed sub-goal of each scout, shape (K,).
        feedback : array_like
            The commander's answers, 1 accept and 0 reject, shape (K,).
        """
        feedback = np.asarray(feedback, dtype=float)
        _message_index(feedback[None])  # a clear error for an answer that is not 0/1
        marginal = self._chosen_marginals(fbar, plans, np.asarray(proposal)[None])[:, 0]
        self.log_weights += np.log(marginal) @ feedback + np.log1p(-marginal) @ (1 - feedback)

    def expected_change(self, fbar, plans) -> np.ndarray:
        """E_{m ~ p(m | tau, feedback so far)} ||E[theta | m, ...] - E[theta | ...]|| per plan.

        The proposal criterion of section 4.2.2.3 with BU the posterior. To bound its cost,
        the sum over theta runs over the grid points holding weight (at least ``PRUNE`` of the
        largest) and, when more than ``MAX_POINTS`` do, over ``MAX_POINTS`` of them drawn by
        systematic resampling (deterministic); ``observe`` and ``mean`` use every point.

        Parameters
        ----------
        fbar : numpy.ndarray
            Expected fluents of every plan, shape (P, F).
        plans : numpy.ndarray of int
            The joint plans, shape (P, K).

        Returns
        -------
        numpy.ndarray
            The expected change of the posterior mean for each plan, shape (P,).
        """
        grid, weights = self._support()
        marginal = self._chosen_marginals(fbar, plans, plans, grid)  # (G, P, K)
        # p(m | tau) for every message in ``all_feedbacks`` order (first scout most
        # significant), built as an outer product over the scouts
        likelihood = weights[:, None, None] * np.ones((1, len(plans), 1))
        for k in range(plans.shape[1]):
            q = marginal[:, :, k, None]
            pair = np.concatenate([1 - q, q], axis=-1)  # (G, P, 2): reject, accept
            likelihood = (likelihood[..., :, None] * pair[..., None, :]).reshape(
                len(grid), len(plans), -1
            )
        predictive = likelihood.sum(0)  # (P, M)
        means = np.einsum("gpm,gf->pmf", likelihood, grid, optimize=True)
        means /= predictive[..., None]
        change = np.linalg.norm(means - weights @ grid, axis=-1)
        return (predictive * change).sum(-1)

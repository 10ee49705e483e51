"""The scouts' model of the commander: value belief, Boltzmann plan model, feedback likelihood.

theta is the commander's value function on the 4-simplex (weights of time, devices
investigated, tiles explored, resources collected). Declared once in numpyro so that the
closed-form level-1 gradient (inference.tom, eq. 4.4) can be checked against ``jax.grad`` of the
log density, and a full posterior over theta can be sampled with NUTS.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpyro
import numpyro.distributions as dist
from jax.scipy.special import logsumexp

# Boltzmann rationality beta_1 of eq. 4.2 (the text only says beta_1 >= 0). The fluents are
# fractions, so a plan that investigates one more of 8 devices gains 0.125; with beta_1 = 100
# a plan better by 0.05 on a fluent weighted 0.3 is exp(1.5) ~ 4.5 times as likely. Chosen
# (with eta0 of inference.tom) on a noise-free synthetic commander before any group comparison:
# beta_1 = 40 left the accept probabilities of the 4 sub-goals nearly flat.
BETA_1 = 100.0
# Clip probabilities away from 0 and 1 so that a certain accept/reject stays finite in logs.
PROBABILITY_FLOOR = 1e-6


def plan_log_probs(theta, fbar, beta1: float = BETA_1):
    """Return log p(tau; theta) of eq. 4.2 for every plan: a softmax of beta_1 theta^T fbar(tau).

    Parameters
    ----------
    theta : array_like
        The value function on the simplex, shape (4,).
    fbar : array_like
        Expected fluents of every plan, shape (..., plans, 4).
    beta1 : float
        Boltzmann rationality beta_1.

    Returns
    -------
    jax.Array
        Log probabilities over the plans, shape (..., plans).
    """
    logits = beta1 * fbar @ theta
    return logits - logsumexp(logits, axis=-1, keepdims=True)


def value_model(fbars, plans, proposals, feedbacks=None, beta1: float = BETA_1, concentration=1.0):
    """Declare the value belief and the feedback likelihood (eq. 4.2-4.4).

    theta ~ Dirichlet(concentration); in each round, scout i's feedback ~
    Bernoulli(p(tau_i; theta)). With ``concentration`` 1 the prior is flat on the simplex, so
    the log density's gradient is the likelihood's (eq. 4.4).

    Parameters
    ----------
    fbars : array_like
        Expected fluents of every plan in each round that had a proposal, shape (R, P, 4).
    plans : array_like of int
        The joint plans, shape (P, K): each scout's sub-goal.
    proposals : array_like of int
        The proposed sub-goal of each scout in each round, shape (R, K).
    feedbacks : array_like, optional
        Accept (1) or reject (0) of each proposal, shape (R, K); None samples them.
    beta1 : float
        Boltzmann rationality beta_1.
    concentration : float
        The Dirichlet prior's concentration.
    """
    n_fluents = fbars.shape[-1]
    theta = numpyro.sample("theta", dist.Dirichlet(concentration * jnp.ones(n_fluents)))
    log_p = plan_log_probs(theta, fbars, beta1)  # (R, P)
    member = plans[None, :, :] == proposals[:, None, :]  # (R, P, K)
    p = jnp.clip(
        jnp.einsum("rp,rpk->rk", jnp.exp(log_p), member), PROBABILITY_FLOOR, 1 - PROBABILITY_FLOOR
    )
    with numpyro.plate("rounds", fbars.shape[0], dim=-2), numpyro.plate("scouts", plans.shape[1]):
        numpyro.sample("feedback", dist.Bernoulli(probs=p), obs=feedbacks)

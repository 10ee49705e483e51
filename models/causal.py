"""Causal theory induction (section 3.2): the bottom-up beta and top-down gamma theories.

Bottom-up (instance level, section 3.2.1): independent Dirichlet beliefs over which attribute
values (lever position, lever colour) and which action kinds take part in causal events. A
global Dirichlet ``alpha^G`` persists across rooms; each room starts a local one scaled into
[1, 10] from it (`local_from_global`). The subchain likelihood is the naive-Bayes product of
eq. 3.8, each factor the Dirichlet's predictive mean (the conjugate posterior mean; the text
draws a sample instead, the mean keeps the agent deterministic given its seed).

Top-down (abstract level, section 3.2.2): a Dirichlet over atomic schemas (CC, CE, chain),
p(g^A | g^M) = exp(-D(g^A, g^M)) / Z (eq. 3.10) with D the graph edit distance, the abstract
prior p(g^A) = sum_M p(g^A | g^M) p(g^M) (eq. 3.9), and the flow down to instantiated schemas
(eq. 3.11, uniform over instantiations consistent with the solutions found), chains (eq. 3.12)
and subchains (eq. 3.13). `subchain_posterior` is eq. 3.14.

The numpyro models declare the same Dirichlet-multinomial beliefs so that MCMC can check the
closed-form conjugate updates the agent uses (tests/test_causal_model.py).
"""

from __future__ import annotations

import numpy as np

ATOMIC_SCHEMAS = ("CC", "CE", "chain")
ACTION_KINDS = ("push lever", "pull lever", "push door")


def bottom_up_model(
    position_alpha,
    colour_alpha,
    action_alpha,
    position_counts=None,
    colour_counts=None,
    action_counts=None,
):
    """Declare the beta theory: Dirichlet priors over attribute values and actions (section 3.2.1).

    The posterior of each ``theta`` is Dirichlet(alpha + counts) (`dirichlet_posterior`).

    Parameters
    ----------
    position_alpha, colour_alpha, action_alpha : array_like
        The prior (global or local) Dirichlet parameters over lever positions, lever colours
        and action kinds.
    position_counts, colour_counts, action_counts : array_like, optional
        How many causal events were observed with each value; None samples the prior only.
    """
    # numpyro and JAX: 1.1 s, not at module level: the agent's exact path needs only numpy, and
    # `howwhy openlock --help` reads this module
    import numpyro
    import numpyro.distributions as dist

    for name, alpha, counts in (
        ("position", position_alpha, position_counts),
        ("colour", colour_alpha, colour_counts),
        ("action", action_alpha, action_counts),
    ):
        theta = numpyro.sample(f"theta_{name}", dist.Dirichlet(np.asarray(alpha, dtype=float)))
        if counts is not None:
            counts = np.asarray(counts)
            numpyro.sample(f"events_{name}", dist.Multinomial(int(counts.sum()), theta), obs=counts)


def top_down_model(atomic_alpha, schema_counts=None):
    """Declare the gamma theory's root: a Dirichlet over atomic schemas (section 3.2.2).

    Parameters
    ----------
    atomic_alpha : array_like
        Dirichlet parameters over the atomic schemas (`ATOMIC_SCHEMAS` order).
    schema_counts : array_like, optional
        One count per finished room, on the atomic schema it was; None samples the prior only.
    """
    import numpyro  # 1.1 s (see bottom_up_model)
    import numpyro.distributions as dist

    gamma = numpyro.sample("gamma", dist.Dirichlet(np.asarray(atomic_alpha, dtype=float)))
    if schema_counts is not None:
        counts = np.asarray(schema_counts)
        numpyro.sample("rooms", dist.Multinomial(int(counts.sum()), gamma), obs=counts)


def dirichlet_posterior(alpha, counts) -> np.ndarray:
    """Update a Dirichlet by multinomial counts (the conjugate posterior).

    Parameters
    ----------
    alpha : array_like
        Prior Dirichlet parameters.
    counts : array_like
        Observed counts, the same shape as ``alpha``.

    Returns
    -------
    numpy.ndarray
        The posterior parameters ``alpha + counts``.
    """
    return np.asarray(alpha, dtype=float) + np.asarray(counts, dtype=float)


def dirichlet_mean(alpha) -> np.ndarray:
    """Return a Dirichlet's mean, its predictive probabilities.

    Parameters
    ----------
    alpha : array_like
        Dirichlet parameters, over the last axis.

    Returns
    -------
    numpy.ndarray
        ``alpha`` normalised to sum to 1 over the last axis.
    """
    alpha = np.asarray(alpha, dtype=float)
    return alpha / alpha.sum(axis=-1, keepdims=True)


def local_from_global(alpha_global, low: float = 1.0, high: float = 10.0) -> np.ndarray:
    """Scale the global Dirichlet into a room's local one, ``k * alpha^G`` (section 3.2.1).

    The largest global parameter maps to ``high`` and the others keep their ratio to it,
    floored at ``low`` so that no value is ruled out; a flat global belief gives all ``low``.

    Parameters
    ----------
    alpha_global : array_like
        The global Dirichlet parameters, over the last axis.
    low, high : float
        The range of the local parameters.

    Returns
    -------
    numpy.ndarray
        The local Dirichlet parameters, the shape of ``alpha_global``.
    """
    alpha = np.asarray(alpha_global, dtype=float)
    top = alpha.max(axis=-1, keepdims=True)
    flat = np.isclose(alpha.min(axis=-1, keepdims=True), top)
    scaled = np.maximum(low, alpha * (high / top))
    return np.where(flat, low, scaled)


def subchain_likelihood(
    position_alpha, colour_alpha, action_alpha, positions, colours, actions
) -> np.ndarray:
    """Score subchains by the naive-Bayes likelihood of eq. 3.8.

    p(rho_i | c_i; beta) ~ p(rho | a_i) * prod_j p(rho | phi_ij); with p(rho) uniform,
    p(rho | value) is proportional to that value's Dirichlet predictive mean.

    Parameters
    ----------
    position_alpha, colour_alpha, action_alpha : array_like
        The room's Dirichlet parameters over positions, colours and action kinds.
    positions, colours, actions : array_like of int
        Each subchain's position, colour and action kind (one entry per subchain).

    Returns
    -------
    numpy.ndarray
        The unnormalised likelihood of each subchain.
    """
    return (
        dirichlet_mean(position_alpha)[positions]
        * dirichlet_mean(colour_alpha)[colours]
        * dirichlet_mean(action_alpha)[actions]
    )


def abstract_given_atomic(distances) -> np.ndarray:
    """Return p(g^A | g^M) = exp(-D(g^A, g^M)) / Z (eq. 3.10).

    Parameters
    ----------
    distances : array_like
        Graph edit distances, shape (abstract schemas, atomic schemas).

    Returns
    -------
    numpy.ndarray
        The conditional, each column (atomic schema) summing to 1.
    """
    weights = np.exp(-np.asarray(distances, dtype=float))
    return weights / weights.sum(axis=0, keepdims=True)


def abstract_schema_prior(distances, atomic_alpha) -> np.ndarray:
    """Return the abstract-schema prior p(g^A; gamma) = sum_M p(g^A | g^M) p(g^M; gamma) (eq. 3.9).

    Parameters
    ----------
    distances : array_like
        Graph edit distances, shape (abstract schemas, atomic schemas).
    atomic_alpha : array_like
        The gamma Dirichlet over atomic schemas (its predictive mean is p(g^M; gamma)).

    Returns
    -------
    numpy.ndarray
        One probability per abstract schema.
    """
    return abstract_given_atomic(distances) @ dirichlet_mean(atomic_alpha)


def instantiated_schema_prior(abstract_of, consistent, abstract_prior) -> np.ndarray:
    """Return p(g^I | do(q)) = sum_A p(g^I | g^A, do(q)) p(g^A) (eq. 3.11).

    Uniform over the instantiations of each abstract schema.

    Parameters
    ----------
    abstract_of : array_like of int
        ``abstract_of[i]`` is the abstract schema of instantiated schema i.
    consistent : array_like of bool
        Whether instantiated schema i contains the solutions found so far (and nothing pruned).
    abstract_prior : array_like
        p(g^A), one entry per abstract schema.

    Returns
    -------
    numpy.ndarray
        One probability per instantiated schema; unnormalised when some abstract schema has no
        consistent instantiation left (its mass is dropped).
    """
    abstract_of = np.asarray(abstract_of)
    consistent = np.asarray(consistent, dtype=bool)
    per_abstract = np.bincount(abstract_of[consistent], minlength=len(abstract_prior))
    share = np.divide(
        abstract_prior, per_abstract, out=np.zeros(len(abstract_prior)), where=per_abstract > 0
    )
    return np.where(consistent, share[abstract_of], 0.0)


def chain_prior(schema_chains, schema_prior, num_chains: int) -> np.ndarray:
    """Return p(c | do(q)) = sum_I p(c | g^I) p(g^I) (eq. 3.12).

    Uniform over the chains of each instantiated schema.

    Parameters
    ----------
    schema_chains : array_like of int
        The chains of each instantiated schema, shape (schemas, chains per schema).
    schema_prior : array_like
        p(g^I), one entry per instantiated schema.
    num_chains : int
        The number of chains in the space.

    Returns
    -------
    numpy.ndarray
        One probability per chain.
    """
    schema_chains = np.asarray(schema_chains)
    weights = np.repeat(np.asarray(schema_prior) / schema_chains.shape[1], schema_chains.shape[1])
    return np.bincount(schema_chains.ravel(), weights=weights, minlength=num_chains)


def subchain_posterior(likelihood, prior) -> np.ndarray:
    """Combine likelihood and prior into the subchain posterior (eq. 3.14).

    p(c_i | rho, do(tau, q)) ~ p(rho | c_i; beta) p(c_i | do(tau, q); gamma).

    Parameters
    ----------
    likelihood : array_like
        p(rho | c_i; beta) per subchain (`subchain_likelihood`).
    prior : array_like
        p(c_i | do(tau, q); gamma) per subchain.

    Returns
    -------
    numpy.ndarray
        The normalised posterior (all zeros when the joint mass is zero).
    """
    joint = np.asarray(likelihood, dtype=float) * np.asarray(prior, dtype=float)
    total = joint.sum()
    return joint / total if total > 0 else joint

"""The grammar posterior of eq. 2.4 in numpyro, for a fixed structure G, and its closed form.

p(G|X) = exp(-alpha |G|) prod_i p(x_i|G) / Z with Dirichlet priors on each Or-node's branch
probabilities: ``grammar_posterior_model`` declares it from the Viterbi parse counts
(``howwhy.models.grammar.branch_counts``), ``exact_branch_posterior`` is its conjugate
posterior (the numpyro model is the oracle that tests and NUTS check it against).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BranchCounts:
    """Parse counts of each Or-node's branches (rule indices in grammar order).

    Attributes
    ----------
    or_nodes : tuple of str
        The Or-nodes, in grammar order.
    rule_indices : tuple of tuple of int
        Each Or-node's rules (its branches), as indices into the grammar's rules.
    counts : tuple of numpy.ndarray
        Each Or-node's branch counts, one per rule in ``rule_indices``.
    """

    or_nodes: tuple[str, ...]
    rule_indices: tuple[tuple[int, ...], ...]
    counts: tuple[np.ndarray, ...]


def grammar_posterior_model(counts: BranchCounts, size: float, alpha: float, concentration=1.0):
    """Declare the numpyro model of eq. 2.4 for a fixed structure G.

    theta_A ~ Dirichlet(concentration) per Or-node A (its branch probabilities);
    log p(X|G, theta) = sum_A sum_b n_Ab log theta_Ab from the parse counts n (unique
    derivations; Viterbi counts otherwise); the size prior exp(-alpha |G|) enters as
    ``numpyro.factor`` (constant in theta, it ranks structures).

    Parameters
    ----------
    counts : BranchCounts
        The parse counts n of each Or-node's branches.
    size : float
        The description length |G| of the structure.
    alpha : float
        The weight of the size prior.
    concentration : float
        The Dirichlet concentration of each Or-node's branch probabilities.
    """
    # JAX and numpyro: 1.1 s; `import howwhy.inference.gep` reads this module (models.grammar)
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist

    numpyro.factor("size_prior", -alpha * size)
    for k, (name, n) in enumerate(zip(counts.or_nodes, counts.counts, strict=True)):
        theta = numpyro.sample(f"theta_{k}", dist.Dirichlet(jnp.full(len(n), float(concentration))))
        numpyro.factor(f"parses_{name}", jnp.sum(jnp.asarray(n) * jnp.log(theta)))


def exact_branch_posterior(counts: BranchCounts, concentration: float = 1.0):
    """Compute the conjugate posterior Dirichlet(concentration + n) of each Or-node.

    MAP is (n + c - 1) / (N + K(c - 1)), defined for c >= 1.

    Parameters
    ----------
    counts : BranchCounts
        The parse counts n of each Or-node's branches.
    concentration : float
        The prior's Dirichlet concentration c.

    Returns
    -------
    means : list of numpy.ndarray
        Each Or-node's posterior mean branch probabilities.
    sds : list of numpy.ndarray
        Their posterior standard deviations.
    maps : list of numpy.ndarray or None
        Their posterior modes (MAP); None for each when c < 1.
    """
    means, sds, maps = [], [], []
    for n in counts.counts:
        a = concentration + np.asarray(n, dtype=float)
        total = a.sum()
        mean = a / total
        means.append(mean)
        sds.append(np.sqrt(mean * (1 - mean) / (total + 1)))
        maps.append((a - 1) / (total - len(a)) if concentration >= 1 else None)
    return means, sds, maps

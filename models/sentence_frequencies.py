"""Dirichlet-categorical model of how often each distinct demonstration sentence occurs.

The smallest real model of the toolkit: it exercises the numpyro -> NUTS -> arviz path on the
OpenBottle corpus and has a closed-form posterior to check MCMC against.

    pi ~ Dirichlet(concentration * 1_K),    n | pi ~ Multinomial(N, pi)
    pi | n ~ Dirichlet(concentration + n)   (conjugacy)
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist


def sentence_frequency_model(counts, concentration: float = 1.0):
    """numpyro model of the counts of K distinct sentences."""
    counts = jnp.asarray(counts)
    pi = numpyro.sample("pi", dist.Dirichlet(jnp.full(counts.shape[-1], concentration)))
    numpyro.sample("counts", dist.Multinomial(total_count=counts.sum(), probs=pi), obs=counts)


def exact_posterior(counts, concentration: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Posterior mean and standard deviation of pi from the conjugate Dirichlet."""
    alpha = concentration + np.asarray(counts, dtype=float)
    total = alpha.sum()
    mean = alpha / total
    sd = np.sqrt(mean * (1 - mean) / (total + 1))
    return mean, sd

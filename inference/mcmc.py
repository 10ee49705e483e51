"""NUTS driver: run a numpyro model and return arviz InferenceData."""

from __future__ import annotations

import jax
from numpyro.infer import MCMC, NUTS

from howwhy.inference.diagnostics import to_inference_data


def run_nuts(
    model,
    *args,
    seed: int = 0,
    num_warmup: int = 500,
    num_samples: int = 1000,
    num_chains: int = 2,
    progress_bar: bool = False,
    coords: dict | None = None,
    dims: dict | None = None,
    labels: dict | None = None,
    **kwargs,
):
    """Sample ``model(*args, **kwargs)`` with NUTS.

    Chains run one after another (``chain_method="sequential"``): on a 2-core CPU that avoids
    asking JAX for extra host devices, and R-hat still needs at least two chains.

    Parameters
    ----------
    model : callable
        A numpyro model.
    *args, **kwargs
        Passed to the model.
    seed : int
        Seed of the ``jax.random`` key.
    num_warmup, num_samples, num_chains : int
        NUTS warm-up steps, kept draws per chain, and chains.
    progress_bar : bool
        Numpyro's progress bar.
    coords, dims, labels : dict, optional
        Names of the posterior's dimensions and labels of their entries
        (`howwhy.inference.diagnostics.to_inference_data`); they never reach the model.

    Returns
    -------
    mcmc : numpyro.infer.MCMC
        The sampler, after its run.
    idata : arviz.InferenceData
        The posterior (and sample statistics) with named dimensions.
    """
    mcmc = MCMC(
        NUTS(model),
        num_warmup=num_warmup,
        num_samples=num_samples,
        num_chains=num_chains,
        chain_method="sequential",
        progress_bar=progress_bar,
    )
    mcmc.run(jax.random.PRNGKey(seed), *args, **kwargs)
    return mcmc, to_inference_data(mcmc, coords=coords, dims=dims, labels=labels)

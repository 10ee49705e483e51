"""NUTS driver: run a numpyro model and return arviz InferenceData."""

from __future__ import annotations

import jax
from numpyro.infer import MCMC, NUTS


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
    """Sample ``model(*args, **kwargs)`` with NUTS; returns ``(mcmc, idata)``.

    Chains run one after another (``chain_method="sequential"``): on a 2-core CPU that avoids
    asking JAX for extra host devices, and R-hat still needs at least two chains.
    ``coords``, ``dims`` and ``labels`` name the posterior's dimensions
    (``howwhy.inference.diagnostics.to_inference_data``); they never reach the model.
    """
    from howwhy.inference.diagnostics import to_inference_data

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

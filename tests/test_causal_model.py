"""models/causal.py: conjugate updates agree with NUTS; eq. 3.8-3.14 pieces behave."""

import numpy as np
import pytest

from howwhy.inference import diagnostics
from howwhy.inference.mcmc import run_nuts
from howwhy.models import causal


def test_nuts_agrees_with_the_conjugate_bottom_up_posterior():
    prior = causal.local_from_global(np.array([3.0, 1.0, 1.0, 2.0, 1.0, 1.0, 1.0]))
    position_counts = np.array([5, 0, 0, 3, 0, 1, 0])
    colour_counts, action_counts = np.array([0, 9]), np.array([8, 0, 1])
    _, idata = run_nuts(
        causal.bottom_up_model,
        prior,
        np.ones(2),
        np.ones(3),
        position_counts,
        colour_counts,
        action_counts,
        seed=1,
        num_warmup=200,
        num_samples=300,
        num_chains=2,
    )
    summary = diagnostics.summary_table(idata)
    assert summary["r_hat"].max() < 1.02
    for name, alpha, counts in (
        ("position", prior, position_counts),
        ("colour", np.ones(2), colour_counts),
        ("action", np.ones(3), action_counts),
    ):
        exact = causal.dirichlet_mean(causal.dirichlet_posterior(alpha, counts))
        sampled = idata.posterior[f"theta_{name}"].mean(dim=("chain", "draw")).values
        assert np.abs(sampled - exact).max() < 0.03, name


def test_nuts_agrees_with_the_conjugate_top_down_posterior():
    counts = np.array([4.0, 1.0, 0.0])
    _, idata = run_nuts(
        causal.top_down_model, np.ones(3), counts, seed=2, num_warmup=200, num_samples=300
    )
    exact = causal.dirichlet_mean(causal.dirichlet_posterior(np.ones(3), counts))
    sampled = idata.posterior["gamma"].mean(dim=("chain", "draw")).values
    assert np.abs(sampled - exact).max() < 0.03


def test_local_dirichlet_is_scaled_into_1_10():
    local = causal.local_from_global(np.array([1.0, 5.0, 20.0]))
    assert local.max() == 10 and local.min() >= 1 and local[1] == pytest.approx(2.5)
    assert (causal.local_from_global(np.full(4, 7.0)) == 1).all()


def test_subchain_likelihood_is_the_naive_bayes_product():
    value = causal.subchain_likelihood(
        np.array([1.0, 3.0]),
        np.array([1.0, 1.0]),
        np.array([2.0, 2.0]),
        np.array([1]),
        np.array([0]),
        np.array([0]),
    )
    assert value[0] == pytest.approx(0.75 * 0.5 * 0.5)


def test_abstract_prior_and_flow_down_are_distributions():
    distances = np.array([[0.0, 4.0, 3.0], [4.0, 0.0, 3.0], [2.0, 2.0, 1.0]])
    given = causal.abstract_given_atomic(distances)
    np.testing.assert_allclose(given.sum(axis=0), 1.0)
    prior = causal.abstract_schema_prior(distances, np.array([10.0, 1.0, 1.0]))
    assert prior.sum() == pytest.approx(1.0) and prior.argmax() == 0
    abstract_of = np.array([0, 0, 1, 2, 2])
    consistent = np.array([True, False, True, True, True])
    schema = causal.instantiated_schema_prior(abstract_of, consistent, prior)
    assert schema[1] == 0 and schema[0] == pytest.approx(prior[0])
    assert schema[3] == pytest.approx(prior[2] / 2) and schema.sum() == pytest.approx(1.0)
    chains = causal.chain_prior(np.array([[0, 1], [1, 2], [0, 2], [2, 3], [1, 3]]), schema, 4)
    assert chains.sum() == pytest.approx(1.0)
    posterior = causal.subchain_posterior(np.array([1.0, 0.0, 1.0, 1.0]), chains)
    assert posterior[1] == 0 and posterior.sum() == pytest.approx(1.0)

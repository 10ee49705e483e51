import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist

from howwhy.inference import diagnostics
from howwhy.inference.mcmc import run_nuts
from howwhy.models.sentence_frequencies import exact_posterior, sentence_frequency_model


def normal_mean_model(y):
    mu = numpyro.sample("mu", dist.Normal(0.0, 10.0))
    numpyro.sample("y", dist.Normal(mu, 1.0), obs=y)


def test_summary_plots_and_convergence_on_a_tiny_model(tmp_path):
    y = jnp.asarray(np.random.default_rng(0).normal(2.0, 1.0, size=50))
    _, idata = run_nuts(normal_mean_model, y, num_warmup=500, num_samples=1500, seed=1)
    table = diagnostics.summary_table(idata)
    assert {"mean", "sd", "hdi_3%", "hdi_97%", "ess_bulk", "ess_tail", "r_hat"} <= set(table)
    posterior_sd = 1 / np.sqrt(50 + 1 / 100)  # conjugate normal: sd of mu given y
    assert abs(table.loc["mu", "mean"] - float(y.mean())) < 0.2 * posterior_sd
    assert abs(table.loc["mu", "sd"] - posterior_sd) < 0.1 * posterior_sd
    report = diagnostics.check_convergence(idata)
    assert report.ok, report.problems
    fig = diagnostics.plot_trace(idata)
    fig.savefig(tmp_path / "trace.png")
    assert (tmp_path / "trace.png").stat().st_size > 1000


def test_check_flags_chains_that_disagree():
    import arviz as az

    stuck = np.stack([np.zeros(500), np.ones(500)]) + np.random.default_rng(0).normal(
        0, 0.01, (2, 500)
    )
    report = diagnostics.check_convergence(az.from_dict(posterior={"mu": stuck}))
    assert not report.ok
    assert any("r_hat" in p for p in report.problems)


def test_nuts_agrees_with_conjugate_dirichlet():
    counts = np.array([29, 20, 10, 6])
    _, idata = run_nuts(sentence_frequency_model, counts, num_warmup=400, num_samples=800)
    table = diagnostics.summary_table(idata)
    mean, sd = exact_posterior(counts)
    nuts_mean = table["mean"].to_numpy()
    np.testing.assert_allclose(nuts_mean, mean, atol=4 * sd.max() / np.sqrt(400))

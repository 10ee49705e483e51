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


def _named(idata) -> set[str]:
    """Every dimension name of every group (chain and draw aside)."""
    return {d for g in idata.groups() for d in idata[g].dims} - {"chain", "draw"}


def test_posteriors_written_by_studies_have_named_dimensions(tmp_path):
    import arviz as az

    from howwhy.studies.bottle.diagnostics_demo import sentence_posterior

    idata = sentence_posterior(np.array([5, 3, 2]), ["a b", "c", "d e"], seed=0, samples=30)
    path = tmp_path / "posterior.nc"
    idata.to_netcdf(str(path), engine="h5netcdf")
    back = az.from_netcdf(str(path))
    assert back.posterior["pi"].dims == ("chain", "draw", "sentence")
    assert back.observed_data["counts"].dims == ("sentence",)
    assert list(back.posterior["sentence_label"].values) == ["a b", "c", "d e"]
    assert not any("_dim_" in d for d in _named(back)), _named(back)
    # positions stay integers, so summary rows keep their names
    assert list(diagnostics.summary_table(back).index) == ["pi[0]", "pi[1]", "pi[2]"]


def test_branch_posterior_names_each_or_node_s_branches():
    from howwhy.models.grammar import Grammar, branch_counts
    from howwhy.studies.bottle.grammar_induction import branch_posterior

    grammar = Grammar.from_string("S -> 'a' S [0.4] | 'b' [0.6]", "tiny")
    counts = branch_counts(grammar, [["b"], ["a", "b"], ["a", "a", "b"]])
    idata = branch_posterior(grammar, counts, seed=0, warmup=30, samples=30)
    assert idata.posterior["theta_0"].dims == ("chain", "draw", "S_branch")
    assert list(idata.posterior["S_branch_label"].values) == ["S -> 'a' S", "S -> 'b'"]
    assert not any("_dim_" in d for d in _named(idata))


def test_value_posterior_names_the_fluents():
    from howwhy.sims.scout.names import FLUENTS
    from howwhy.studies.scout.alignment import simulate_participant
    from howwhy.studies.scout.posterior import value_posterior

    game = simulate_participant("explanation", 0, 3, include_forecast=True)
    _, _, idata = value_posterior(game, seed=0, num_samples=30)
    assert idata.posterior["theta"].dims == ("chain", "draw", "fluent")
    assert tuple(idata.posterior["fluent_label"].values) == FLUENTS
    assert idata.observed_data["feedback"].dims == ("rounds", "scouts")
    assert not any("_dim_" in d for d in _named(idata))


def test_trace_plot_axes_are_labelled():
    import arviz as az
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)
    idata = az.from_dict(posterior={"mu": rng.normal(size=(2, 50))})
    fig = diagnostics.plot_trace(idata)
    density, draws = fig.axes
    assert (density.get_xlabel(), density.get_ylabel()) == ("mu", "density")
    assert (draws.get_xlabel(), draws.get_ylabel()) == ("draw (after warm-up)", "mu")
    plt.close(fig)

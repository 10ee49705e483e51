"""arviz diagnostics for numpyro posteriors: summary tables, plots, convergence checks."""

from __future__ import annotations

from dataclasses import dataclass

import arviz as az
import numpy as np

DEFAULT_MAX_RHAT = 1.01  # Vehtari et al. (2021): trust a chain only with R-hat below 1.01
DEFAULT_MIN_ESS = 400  # bulk and tail effective sample size, same source


def to_inference_data(mcmc, coords=None, dims=None, labels=None) -> az.InferenceData:
    """Convert a numpyro MCMC run to arviz InferenceData (posterior and sample stats).

    Parameters
    ----------
    mcmc : numpyro.infer.MCMC
        The sampler, after ``run``.
    coords : dict, optional
        A dimension's coordinate values (arviz's convention).
    dims : dict, optional
        A variable's dimension names, so that the NetCDF file says what each axis indexes
        (``pi`` over ``sentence``) instead of ``pi_dim_0``.
    labels : dict, optional
        One name per position of a dimension, stored as the extra coordinate ``<dim>_label``
        beside the integer positions, so that summary rows keep their ``pi[0]`` names.

    Returns
    -------
    arviz.InferenceData
        The posterior and sample statistics with named dimensions.
    """
    idata = az.from_numpyro(mcmc, coords=coords, dims=dims)
    for dim, names in (labels or {}).items():
        for group in idata.groups():
            dataset = idata[group]
            if dim in dataset.dims:
                idata[group] = dataset.assign_coords(
                    {f"{dim}_label": (dim, [str(n) for n in names])}
                )
    return idata


def summary_table(idata, var_names=None, hdi_prob: float = 0.94):
    """Summarise a posterior: mean, sd, HDI, ESS (bulk, tail) and R-hat per parameter.

    Parameters
    ----------
    idata : arviz.InferenceData
        The posterior.
    var_names : list of str, optional
        The variables to summarise (default: all).
    hdi_prob : float
        The HDI's probability mass.

    Returns
    -------
    pandas.DataFrame
        One row per parameter; a study writes it with
        ``table.to_csv(path, index_label="parameter")``.
    """
    return az.summary(idata, var_names=var_names, hdi_prob=hdi_prob, round_to="none")


def plot_trace(idata, var_names=None):
    """Draw a trace plot: one row per variable, its density (left) and draws (right) per chain.

    Parameters
    ----------
    idata : arviz.InferenceData
        The posterior.
    var_names : list of str, optional
        The variables to draw (default: all).

    Returns
    -------
    matplotlib.figure.Figure
        The figure, each axis labelled.
    """
    axes = np.atleast_2d(az.plot_trace(idata, var_names=var_names, compact=True))
    for density, draws in axes:
        name = draws.get_title() or "value"
        density.set(xlabel=name, ylabel="density")
        draws.set(xlabel="draw (after warm-up)", ylabel=name)
    fig = axes[0, 0].figure
    fig.tight_layout()
    return fig


def plot_posterior(idata, var_names=None, hdi_prob: float = 0.94):
    """Draw the posterior densities with their HDI and mean.

    Parameters
    ----------
    idata : arviz.InferenceData
        The posterior.
    var_names : list of str, optional
        The variables to draw (default: all).
    hdi_prob : float
        The HDI's probability mass.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    axes = az.plot_posterior(idata, var_names=var_names, hdi_prob=hdi_prob)
    fig = np.asarray(axes).ravel()[0].figure
    fig.tight_layout()
    return fig


@dataclass(frozen=True)
class ConvergenceReport:
    """What `check_convergence` found: one line per problem, and the extremes it checked."""

    problems: tuple[str, ...]
    max_rhat: float
    min_ess_bulk: float
    min_ess_tail: float

    @property
    def ok(self) -> bool:
        """Whether no parameter was flagged."""
        return not self.problems


def check_convergence(
    idata, var_names=None, max_rhat: float = DEFAULT_MAX_RHAT, min_ess: float = DEFAULT_MIN_ESS
) -> ConvergenceReport:
    """Flag every parameter with R-hat above ``max_rhat`` or bulk/tail ESS below ``min_ess``.

    Parameters
    ----------
    idata : arviz.InferenceData
        The posterior.
    var_names : list of str, optional
        The variables to check (default: all).
    max_rhat : float
        The largest R-hat accepted.
    min_ess : float
        The smallest bulk and tail effective sample size accepted.

    Returns
    -------
    ConvergenceReport
        The problems found and the largest R-hat and smallest ESS.
    """
    table = summary_table(idata, var_names=var_names)
    problems = []
    for name, row in table.iterrows():
        if not np.isfinite(row["r_hat"]) or row["r_hat"] > max_rhat:
            problems.append(f"{name}: r_hat {row['r_hat']:.3f} > {max_rhat}")
        for column in ("ess_bulk", "ess_tail"):
            if not np.isfinite(row[column]) or row[column] < min_ess:
                problems.append(f"{name}: {column} {row[column]:.0f} < {min_ess}")
    return ConvergenceReport(
        problems=tuple(problems),
        max_rhat=float(table["r_hat"].max()),
        min_ess_bulk=float(table["ess_bulk"].min()),
        min_ess_tail=float(table["ess_tail"].min()),
    )

"""arviz diagnostics for numpyro posteriors: summary tables, plots, convergence checks."""

from __future__ import annotations

from dataclasses import dataclass

import arviz as az
import numpy as np

DEFAULT_MAX_RHAT = 1.01  # Vehtari et al. (2021): trust a chain only with R-hat below 1.01
DEFAULT_MIN_ESS = 400  # bulk and tail effective sample size, same source


def to_inference_data(mcmc, coords=None, dims=None, labels=None) -> az.InferenceData:
    """numpyro MCMC (after ``run``) to arviz InferenceData (posterior + sample stats).

    ``dims`` maps a variable to the names of its dimensions and ``coords`` a dimension to its
    coordinate values (arviz's convention), so the NetCDF file says what each axis indexes
    (``pi`` over ``sentence``) instead of ``pi_dim_0``. ``labels`` maps a dimension to one name
    per position, stored as the extra coordinate ``<dim>_label`` beside the integer positions,
    so summary rows keep their ``pi[0]`` names.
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
    """Mean, sd, HDI, ESS (bulk, tail) and R-hat per parameter (a pandas DataFrame indexed by
    parameter; a study writes it with ``table.to_csv(path, index_label="parameter")``)."""
    return az.summary(idata, var_names=var_names, hdi_prob=hdi_prob, round_to="none")


def plot_trace(idata, var_names=None):
    """Trace plot (density and draws per chain); returns the matplotlib figure.

    One row per variable: its posterior density per chain (left) and its draws per chain
    (right), each axis labelled."""
    axes = np.atleast_2d(az.plot_trace(idata, var_names=var_names, compact=True))
    for density, draws in axes:
        name = draws.get_title() or "value"
        density.set(xlabel=name, ylabel="density")
        draws.set(xlabel="draw (after warm-up)", ylabel=name)
    fig = axes[0, 0].figure
    fig.tight_layout()
    return fig


def plot_posterior(idata, var_names=None, hdi_prob: float = 0.94):
    """Posterior densities with HDI and mean; returns the matplotlib figure."""
    axes = az.plot_posterior(idata, var_names=var_names, hdi_prob=hdi_prob)
    fig = np.asarray(axes).ravel()[0].figure
    fig.tight_layout()
    return fig


@dataclass(frozen=True)
class ConvergenceReport:
    problems: tuple[str, ...]
    max_rhat: float
    min_ess_bulk: float
    min_ess_tail: float

    @property
    def ok(self) -> bool:
        return not self.problems


def check_convergence(
    idata, var_names=None, max_rhat: float = DEFAULT_MAX_RHAT, min_ess: float = DEFAULT_MIN_ESS
) -> ConvergenceReport:
    """Flag every parameter with R-hat above ``max_rhat`` or bulk/tail ESS below ``min_ess``."""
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

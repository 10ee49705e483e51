"""The NUTS posterior over the value function theta from one game's accept/reject feedback.

One function for the study (participant 0 of the explanation format) and for
`howwhy scout analyze --posterior` (every logged game with forecasts): eq. 4.3's likelihood
under a flat Dirichlet prior (``howwhy.models.scout.value_model``), sampled with NUTS and set
against the scouts' running point estimate thetabar and the commander's theta*.
"""

from __future__ import annotations

import numpy as np

from howwhy.inference.tom import GridPosterior
from howwhy.models.scout import value_model
from howwhy.sims.scout.forecast import joint_plans
from howwhy.sims.scout.names import FLUENTS, SUBGOALS
from howwhy.studies.scout.analysis import decile_rows


def value_posterior_inputs(game: list[dict]):
    """(fbars, plans, proposals, feedbacks) of the rounds of ``game`` that had a proposal."""
    rounds = [r for r in game if r.get("proposal") and "forecast" in r]
    if not rounds:
        raise ValueError(f"participant {game[0]['participant']}: no rounds with a forecast")
    plans = joint_plans(len(rounds[0]["proposal"]))
    fbars = np.array([r["forecast"] for r in rounds])
    proposals = np.array([[SUBGOALS.index(g) for g in r["proposal"]] for r in rounds])
    feedbacks = np.array([r["feedback"] for r in rounds], dtype=float)
    return fbars, plans, proposals, feedbacks


def value_posterior(game: list[dict], seed: int, num_samples: int = 500):
    """NUTS over theta from ``game``'s feedback (2 chains, ``num_samples`` warm-up and draws).

    Returns ``(result, summary, idata)``: the JSON-able result (posterior mean, thetabar,
    theta*, both L2 distances to theta*, max R-hat), arviz's summary table and the samples.
    Raises ValueError when the game logged no forecasts.
    """
    # NUTS and arviz: 1.6 s; the study's workers import this module for exact_posterior_l2 only
    from howwhy.inference import diagnostics
    from howwhy.inference.mcmc import run_nuts

    fbars, plans, proposals, feedbacks = value_posterior_inputs(game)
    _, idata = run_nuts(
        value_model,
        fbars,
        plans,
        proposals,
        feedbacks,
        seed=seed,
        num_warmup=num_samples,
        num_samples=num_samples,
        num_chains=2,
        dims={"theta": ["fluent"], "feedback": ["rounds", "scouts"]},
        labels={"fluent": list(FLUENTS)},
    )
    summary = diagnostics.summary_table(idata)
    check = diagnostics.check_convergence(idata)
    mean = [float(summary.loc[f"theta[{k}]", "mean"]) for k in range(fbars.shape[-1])]
    theta_bar, theta_star = game[-1]["theta_bar"], game[-1]["theta_star"]
    result = {
        "participant": game[0]["participant"],
        "proposals": len(fbars),
        "posterior_mean": mean,
        "theta_bar": theta_bar,
        "theta_star": theta_star,
        "l2_posterior_mean_to_theta_star": float(np.linalg.norm(np.subtract(mean, theta_star))),
        "l2_theta_bar_to_theta_star": float(np.linalg.norm(np.subtract(theta_bar, theta_star))),
        "max_rhat": check.max_rhat,
        "converged": check.ok,
    }
    return result, summary, idata


def exact_posterior_l2(game: list[dict], resolution: int = 30) -> dict:
    """The exact (simplex-grid) posterior over theta after every round of ``game``.

    Returns the L2 to theta* of its mean and of the scouts' thetabar at 10%, ..., 100% of the
    game (the rounds of figure 4.6) and the final posterior mean. Rounds without a proposal
    keep the previous posterior. Needs the game's logged forecasts.
    """
    value_posterior_inputs(game)  # a clear error when there is nothing to condition on
    plans = joint_plans(len(game[0]["executed"]))
    posterior = GridPosterior(len(game[0]["theta_star"]), resolution)
    means = []
    for record in game:
        if record.get("proposal") and "forecast" in record:
            proposal = [SUBGOALS.index(g) for g in record["proposal"]]
            posterior.observe(np.array(record["forecast"]), plans, proposal, record["feedback"])
        means.append(posterior.mean())
    theta_star = np.asarray(game[-1]["theta_star"])
    rows = decile_rows(len(game))
    return {
        "exact_posterior_mean": means[-1].tolist(),
        "l2_exact_by_decile": [float(np.linalg.norm(means[i] - theta_star)) for i in rows],
        "l2_theta_bar_by_decile": [
            float(np.linalg.norm(np.subtract(game[i]["theta_bar"], theta_star))) for i in rows
        ],
    }

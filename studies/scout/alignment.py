"""Chapter 4 study on SYNTHETIC commanders: value alignment under three explanation formats.

Between-subject as in section 4.3: explanation format (proposal only, proposal + explanation,
ritualised explanation) x question type (value-function estimate, behaviour prediction). The
scouts' policy and belief update are identical across formats; only what the commander is
shown differs. Participant j of every format plays map j with value function theta*_j, so the
formats differ only in what they show. The commanders are simulated (studies.scout.commander):
every number here is synthetic. Figure 4.6's measure is the L2 distance between the scouts'
thetabar and theta* at 10%, ..., 100% of the game, with t-tests between formats.
"""

from __future__ import annotations

import numpy as np

from howwhy.studies.run import atomic
from howwhy.studies.run.registry import study
from howwhy.studies.run.report import verdict
from howwhy.studies.run.seeds import derive_rng
from howwhy.studies.scout.names import (
    COMMANDER_ALIASES,
    COMMANDERS,
    DECILES,
    DEFAULT_NOISE_RATIO,
    GROUPS,
    HORIZON_END,
    MAX_PARTICIPANTS,
    MIN_PARTICIPANTS,
    PARTICIPANTS_WHY,
    QUESTIONS,
    UPDATES,
)
from howwhy.studies.scout.options import AlignmentOptions, check_horizon

VALUE_CONCENTRATION = 2.0  # theta*_j ~ Dirichlet(2, 2, 2, 2): varied, rarely extreme
# the commander x forecast-horizon pairs the study reports side by side (``variants``)
VARIANTS = (("noisy", 4), ("bayesian", 4), ("noisy", HORIZON_END), ("bayesian", HORIZON_END))


def participant_setup(index: int, seed: int) -> dict:
    """theta*, map seed and question type of participant ``index`` (shared by all formats)."""
    rng = derive_rng(seed, "participant", index)
    return {
        "theta_star": rng.dirichlet(np.full(4, VALUE_CONCENTRATION)).tolist(),
        "map_seed": int(rng.integers(2**31)),
        "team_seed": int(rng.integers(2**31)),
        "commander_seed": int(rng.integers(2**31)),
        "question": QUESTIONS[index % len(QUESTIONS)],
    }


def simulate_participant(
    group: str,
    index: int,
    seed: int,
    kind: str = "noisy",
    include_forecast: bool = False,
    horizon: int | str = 4,
    update: str = "gradient",
    noise_ratio: float | None = None,
) -> list[dict]:
    """One SYNTHETIC participant's game: its round records (JSON-able).

    ``kind`` the commander (``COMMANDERS``), ``horizon`` and ``update`` the scouts'
    (``TeamSettings``), ``noise_ratio`` the noisy commander's guessed / stated noise (None: the
    default ``PerceptionNoise``).
    """
    # the game (numba, JAX): 2 s; `howwhy scout --help` imports this module
    from howwhy.studies.scout.commander import PerceptionNoise, SyntheticCommander
    from howwhy.studies.scout.game import TeamSettings, play_game

    setup = participant_setup(index, seed)
    settings = TeamSettings(horizon=horizon, update=update)
    noise = None if noise_ratio is None else PerceptionNoise.with_ratio(noise_ratio)
    commander = SyntheticCommander(
        setup["theta_star"],
        setup["commander_seed"],
        kind=kind,
        question=setup["question"],
        noise=noise,
        settings=settings,
    )
    return play_game(
        commander,
        group,
        setup["theta_star"],
        setup["map_seed"],
        setup["team_seed"],
        participant=f"{group}-{index:03d}",
        question=setup["question"],
        settings=settings,
        include_forecast=include_forecast,
    )


def study_unit(
    group: str,
    index: int,
    seed: int,
    kind: str,
    keep_forecast: bool,
    horizon: int | str,
    update: str,
    noise_ratio: float | None = None,
) -> dict:
    """One study game: ``{"records", "exact", "spread"}``, the round records (with forecasts
    only when ``keep_forecast``), ``exact_posterior_l2`` of the game (the exact posterior over
    theta beside thetabar at every decile; None for the noise sweep's games) and the
    plan-to-plan spread of its forecasts (``analysis.forecast_spread``)."""
    # scipy.stats and JAX: 1-2 s (see simulate_participant)
    from howwhy.studies.scout.analysis import forecast_spread
    from howwhy.studies.scout.posterior import exact_posterior_l2

    records = simulate_participant(group, index, seed, kind, True, horizon, update, noise_ratio)
    exact = None
    if noise_ratio is None and any(r["proposal"] for r in records):
        exact = exact_posterior_l2(records)
    spread = forecast_spread(records)
    if not keep_forecast:
        for record in records:
            del record["forecast"]
    return {"records": records, "exact": exact, "spread": spread}


def study_arguments(
    participants: int,
    seed: int,
    commander: str = "noisy",
    horizon: int | str = 4,
    update: str = "gradient",
    posterior_games: int = 1,
) -> dict[str, tuple]:
    """Executor units: one per (format, participant); the first ``posterior_games``
    participants of each format keep their forecasts (the NUTS posterior needs them)."""
    if not isinstance(participants, int) or participants < MIN_PARTICIPANTS:
        raise ValueError(
            f"participants must be at least {MIN_PARTICIPANTS} per format, got {participants!r}"
        )
    if participants > MAX_PARTICIPANTS:
        raise ValueError(
            f"participants must be at most {MAX_PARTICIPANTS} per format ({PARTICIPANTS_WHY}),"
            f" got {participants}"
        )
    commander = COMMANDER_ALIASES.get(commander, commander)
    if commander not in COMMANDERS:
        raise ValueError(f"commander {commander!r} is not one of {', '.join(COMMANDERS)}")
    if update not in UPDATES:
        raise ValueError(f"update {update!r} is not one of {', '.join(UPDATES)}")
    horizon = check_horizon(horizon)
    return {
        f"{group}-{index:03d}": (
            group,
            index,
            seed,
            commander,
            index < posterior_games,
            horizon,
            update,
        )
        for group in GROUPS
        for index in range(participants)
    }


def sweep_arguments(
    participants: int,
    seed: int,
    ratios,
    horizon: int | str = 4,
    update: str = "gradient",
    prefix: str = "sweep-",
) -> dict[str, tuple]:
    """Units of the noise sweep: the noisy commander's proposal-format games at each guessed /
    stated noise ratio, and its explanation-format games once (keys "<prefix>explanation-..."):
    that format states all four fluents in every proposal, so only the stated noise, which the
    sweep holds fixed, reaches its feedback."""
    ratios = [float(r) for r in ratios]
    bad = [r for r in ratios if not r > 0 or not np.isfinite(r)]
    if bad or not ratios:
        raise ValueError(f"noise sweep ratios must be positive numbers, got {ratios!r}")
    horizon = check_horizon(horizon)
    units = {
        f"{prefix}{ratio:g}-proposal-{index:03d}": (
            "proposal",
            index,
            seed,
            "noisy",
            False,
            horizon,
            update,
            ratio,
        )
        for ratio in ratios
        for index in range(participants)
    }
    for index in range(participants):
        units[f"{prefix}explanation-{index:03d}"] = (
            "explanation",
            index,
            seed,
            "noisy",
            False,
            horizon,
            update,
            ratios[0],
        )
    return units


def satisfaction_sequences(games: list[list[dict]]):
    """Padded (attributes, common_mind, scores - 1, lengths) of the rounds with a score."""
    # JAX: 1.4 s (see simulate_participant)
    from howwhy.models.explanation import ATTRIBUTES, attribute_vector

    sequences = [[r for r in game if r.get("satisfaction") is not None] for game in games]
    sequences = [s for s in sequences if s]
    t_max = max(len(s) for s in sequences)
    attributes = np.zeros((len(sequences), t_max, len(ATTRIBUTES)))
    common_mind = np.zeros((len(sequences), t_max))
    scores = np.zeros((len(sequences), t_max), dtype=int)
    for n, sequence in enumerate(sequences):
        for t, record in enumerate(sequence):
            attributes[n, t] = attribute_vector(record["attributes"])
            common_mind[n, t] = record["common_mind"]
            scores[n, t] = record["satisfaction"] - 1
    lengths = np.array([len(s) for s in sequences])
    return attributes, common_mind, scores, lengths


@study(
    "scout-alignment",
    title="Robot scouts: value alignment with SYNTHETIC commanders under 3 explanation formats",
    chapter="chapter 4",
    synthetic=True,
    options=AlignmentOptions,
)
def scout_alignment(ctx):
    """``ctx.options``: the study's `AlignmentOptions`."""
    # scipy.stats: 1 s (see simulate_participant)
    from howwhy.studies.scout.analysis import analyze, pooled_spread, split_games, summary_json

    options = ctx.options
    participants, commander = options.participants, options.commander
    horizon, update, posterior_games = options.horizon, options.update, options.posterior_games
    seed = ctx.seed_for("participants")
    arguments = study_arguments(participants, seed, commander, horizon, update, posterior_games)
    results = ctx.units(study_unit, arguments, "games")
    records = [record for unit in results.values() for record in unit["records"]]
    log = ctx.folder / "games.jsonl"
    atomic.write_text(log, "".join(atomic.json_text(r, indent=None) + "\n" for r in records))
    ctx.attach("table", log.name, "Every round of every synthetic game (JSON Lines)")
    analysis = analyze(records)
    games = split_games(records)
    _write_tables(ctx, analysis)
    ctx.figure(
        "l2_over_game",
        _plot_l2(analysis),
        "Figure 4.6 analogue: L2(thetabar, theta*) "
        "by game progress, mean ± s.e. per explanation format",
    )
    ctx.figure(
        "measures",
        _plot_measures(analysis),
        "Score, value-estimate error and behaviour-prediction accuracy per explanation format",
    )
    exact = {key: unit["exact"] for key, unit in results.items()}
    comparison = _posterior_comparison(ctx, games, exact, posterior_games)
    posterior = comparison.pop("_first_explanation")
    hmm = _fit_utility(ctx, [g for g in games.values() if g[0]["group"] != "proposal"])
    _map_figure(ctx)
    sweep = None
    if options.noise_sweep:
        horizons = list(options.sweep_horizons)
        sweep = _noise_sweep(
            ctx, participants, seed, options.noise_sweep, horizons, horizon, update
        )
    variants = None
    if options.variants:
        variants = _variants(ctx, participants, seed, commander, horizon, update, analysis, results)
    final = {g: analysis["l2"][g][-1] for g in analysis["l2"]}
    first = {g: analysis["l2"][g][0] for g in analysis["l2"]}
    test = analysis["ttests"]["explanation_vs_proposal"][-1]
    approaches = all(final[g] < first[g] for g in final)
    closer = final["explanation"] < final["proposal"]
    ctx.finding(
        "thetabar approaches theta* over the game",
        verdict(passed=approaches),
        "L2 at 10% -> 100%: " + ", ".join(f"{g} {first[g]:.3f} -> {final[g]:.3f}" for g in final),
        test="L2 at the game's end below L2 at 10% in every format",
    )
    ctx.finding(  # the text gives t = -2.64, p = .01 and states no level: read at .05
        "explanation closer than proposal at game end (p < .05)",
        verdict(p=test["p"], level=0.05, direction=test["t"] is not None and test["t"] < 0),
        f"L2 explanation {final['explanation']:.3f} vs proposal {final['proposal']:.3f}, "
        f"{analysis['n']['explanation']} and {analysis['n']['proposal']} games ({commander} "
        f"commander, horizon {horizon}, {update} update)",
        dissertation="t = -2.64, p = .01",
        test=f"Student t = {_fmt(test['t'])}, p = {_fmt(test['p'])}",
    )
    return {
        "headline": (
            f"L2 at game end: proposal {final['proposal']:.3f}, explanation "
            f"{final['explanation']:.3f}, ritualized {final['ritualized']:.3f}; explanation vs "
            f"proposal t = {_fmt(test['t'])}, p = {_fmt(test['p'])} (synthetic {commander}"
            f" commanders, horizon {horizon}, {update} update)"
        ),
        "participants_per_format": participants,
        "commander": commander,
        "horizon": horizon,
        "update": update,
        **summary_json(analysis),
        "approaches_theta_star": approaches,
        "explanation_closer_at_end": closer,
        "value_posterior": posterior,
        "posterior_comparison": comparison,
        "forecast_spread": {
            group: pooled_spread(
                [unit["spread"] for key, unit in results.items() if key.startswith(f"{group}-")]
            )
            for group in GROUPS
        },
        "noise_sweep": sweep,
        "variants": variants,
        "utility_hmm": hmm,
    }


def _posterior_comparison(ctx, games: dict, exact: dict, per_format: int) -> dict:
    """Per format: L2 to theta* of the scouts' thetabar and of the exact (grid) posterior mean
    at every decile over all games, and of the NUTS posterior mean at game end for the first
    ``per_format`` games. Also returns participant 0 of the explanation format's NUTS result
    under the key "_first_explanation" (the study's "value_posterior", with its arviz files)."""
    # JAX and NUTS: 1-2 s (see simulate_participant)
    from howwhy.studies.scout.posterior import value_posterior

    result = {}
    first = None
    with ctx.bar(per_format * len(GROUPS), "NUTS over theta") as advance:
        for group in GROUPS:
            keys = [k for k in exact if k.startswith(f"{group}-") and exact[k] is not None]
            rows = [exact[k] for k in keys]
            nuts_rows = []
            for key in keys[:per_format]:
                game = games[key]
                nuts, summary, idata = value_posterior(
                    game, ctx.seed_for("nuts", key), num_samples=500 if ctx.quick else 1500
                )
                nuts_rows.append({**nuts, "l2_exact": exact[key]["l2_exact_by_decile"][-1]})
                if first is None and group == "explanation":
                    first = nuts
                    atomic.write_frame(ctx.folder / "theta_posterior_summary.csv", summary)
                    ctx.attach(
                        "table",
                        "theta_posterior_summary.csv",
                        f"NUTS posterior over theta from {nuts['proposals']} proposals of "
                        f"{nuts['participant']}: L2 to theta* "
                        f"{nuts['l2_posterior_mean_to_theta_star']:.3f} (posterior mean) vs "
                        f"{nuts['l2_theta_bar_to_theta_star']:.3f} (point estimate thetabar),"
                        f" max R-hat {nuts['max_rhat']:.3f}",
                    )
                    ctx.netcdf("theta_posterior", idata, "NUTS posterior over theta")
                advance()
            result[group] = {
                "games": len(rows),
                "l2_theta_bar_by_decile": np.mean(
                    [r["l2_theta_bar_by_decile"] for r in rows], 0
                ).tolist(),
                "l2_exact_by_decile": np.mean([r["l2_exact_by_decile"] for r in rows], 0).tolist(),
                "nuts_games": [r["participant"] for r in nuts_rows],
                "nuts_l2_theta_bar": _mean_of(nuts_rows, "l2_theta_bar_to_theta_star"),
                "nuts_l2_posterior_mean": _mean_of(nuts_rows, "l2_posterior_mean_to_theta_star"),
                "nuts_l2_exact": _mean_of(nuts_rows, "l2_exact"),
                "nuts_max_rhat": max((r["max_rhat"] for r in nuts_rows), default=None),
            }
    ctx.table(
        "posterior_comparison",
        [
            {
                "format": g,
                "percent_of_game": d,
                "l2_theta_bar": _float(r["l2_theta_bar_by_decile"][i]),
                "l2_exact_posterior_mean": _float(r["l2_exact_by_decile"][i]),
                "games": r["games"],
            }
            for g, r in result.items()
            for i, d in enumerate(DECILES)
        ],
        "L2 to theta* of thetabar and of the exact posterior mean given all feedback so far",
    )
    ctx.note(
        "L2 to theta* at game end, thetabar vs exact posterior mean ("
        + ", ".join(
            f"{g} {r['l2_theta_bar_by_decile'][-1]:.3f} vs {r['l2_exact_by_decile'][-1]:.3f}"
            for g, r in result.items()
        )
        + "); NUTS posterior mean on the first "
        + f"{per_format} game(s) per format: "
        + ", ".join(f"{g} {_fmt(r['nuts_l2_posterior_mean'])}" for g, r in result.items())
    )
    result["_first_explanation"] = first
    return result


def _mean_of(rows: list[dict], key: str) -> float | None:
    return float(np.mean([r[key] for r in rows])) if rows else None


def _variants(ctx, participants, seed, commander, horizon, update, analysis, main_units):
    """Every (commander, horizon) pair of ``VARIANTS`` on the same participants and seed, the
    main run's pair from its own games (``analysis``, ``main_units``): L2 to theta* at 100% per
    format (mean, SD, n), explanation vs proposal (``comparison_row``) and the plan-to-plan
    spread of the forecasts over all the pair's games (issue: report both commanders and both
    horizons of eq. 4.1)."""
    # scipy.stats: 1 s (see simulate_participant)
    from howwhy.studies.scout.analysis import analyze, pooled_spread

    rows = []
    for variant_commander, variant_horizon in VARIANTS:
        if (variant_commander, variant_horizon) == (commander, horizon):
            variant, units = analysis, main_units
        else:
            arguments = study_arguments(
                participants, seed, variant_commander, variant_horizon, update, 0
            )
            prefix = f"variant-{variant_commander}-{variant_horizon}-"
            units = ctx.units(
                study_unit,
                {prefix + key: args for key, args in arguments.items()},
                f"{variant_commander} commander, horizon {variant_horizon}",
            )
            variant = analyze([r for unit in units.values() for r in unit["records"]])
        rows.append(
            {
                "commander": variant_commander,
                "horizon": variant_horizon,
                **comparison_row(variant),
                "forecast_spread": pooled_spread([unit["spread"] for unit in units.values()]),
            }
        )
    ctx.table(
        "commanders_and_horizons",
        [_flat(r) for r in rows],
        "L2(thetabar, theta*) at 100% of the game per format (mean, SD) and explanation vs"
        " proposal (difference with 95% CI, Cohen's d, t, p), with the plan-to-plan SD and"
        " correlations of the forecast fluents, for each commander and forecast horizon of"
        f" eq. 4.1 ({participants} games per format, the same participants and seed)",
    )
    ctx.note(
        "commanders and horizons (explanation vs proposal at 100%): "
        + ", ".join(
            f"{r['commander']} / horizon {r['horizon']}: t = {_fmt(r['t'])}, p = {_fmt(r['p'])},"
            f" d = {_fmt(r['d'])}"
            for r in rows
        )
    )
    return rows


def comparison_row(analysis: dict) -> dict:
    """L2 at 100% per format (mean ``l2_<format>``, SD ``sd_<format>``, ``n_<format>``) and
    explanation vs proposal there: ``difference`` (explanation - proposal) with its ``ci95``,
    Cohen's ``d`` and Student's ``t`` and ``p``."""
    # scipy.stats: 1 s (see simulate_participant)
    from howwhy.studies.scout.analysis import row_effect

    row = {}
    for group in analysis["l2"]:
        sd = analysis["l2_sd"][group]
        row[f"l2_{group}"] = analysis["l2"][group][-1]
        row[f"sd_{group}"] = None if sd is None else sd[-1]
        row[f"n_{group}"] = analysis["n"][group]
    effect = row_effect(row)
    test = analysis["ttests"]["explanation_vs_proposal"][-1]
    return {
        **row,
        "difference": effect["difference"],
        "ci95": effect["ci95"],
        "d": effect["d"],
        "t": test["t"],
        "p": test["p"],
    }


def _flat(row: dict) -> dict:
    """A result row as CSV columns: the interval and the spreads spelled out."""
    flat = {}
    for key, value in row.items():
        if key == "ci95":
            low, high = value or (None, None)
            flat["ci95_low"], flat["ci95_high"] = _float(low), _float(high)
        elif key == "forecast_spread":
            for part in ("sd", "r"):
                for name, v in ((value or {}).get(part) or {}).items():
                    flat[f"{part}_{name}"] = _float(v)
        else:
            flat[key] = _float(value) if isinstance(value, float) else value
    return flat


def _noise_sweep(ctx, participants: int, seed: int, ratios, horizons, horizon, update):
    """Explanation vs proposal at 100% (``comparison_row``) for the noisy commander at each
    noise ratio and forecast horizon (unit keys "sweep-..." at the study's ``horizon``,
    "sweep-h<H>-..." at another)."""
    # scipy.stats, the game and pyplot: 2-3 s (see simulate_participant)
    from howwhy.studies.scout.analysis import analyze
    from howwhy.studies.scout.commander import PerceptionNoise
    from howwhy.studies.scout.figures import plot_noise_effect

    rows = []
    for sweep_horizon in dict.fromkeys(horizons):
        prefix = "sweep-" if sweep_horizon == horizon else f"sweep-h{sweep_horizon}-"
        arguments = sweep_arguments(participants, seed, ratios, sweep_horizon, update, prefix)
        results = ctx.units(study_unit, arguments, f"noise sweep, horizon {sweep_horizon}")
        for ratio in dict.fromkeys(float(r) for r in ratios):
            games = (f"{prefix}{ratio:g}-", f"{prefix}explanation-")
            records = [
                r for key in results if key.startswith(games) for r in results[key]["records"]
            ]
            noise = PerceptionNoise.with_ratio(ratio)
            rows.append(
                {
                    "horizon": sweep_horizon,
                    "ratio": ratio,
                    "guess_sd": noise.guess,
                    "explained_sd": noise.explained,
                    **comparison_row(analyze(records)),
                }
            )
    ctx.table(
        "noise_sweep",
        [_flat(r) for r in rows],
        "Noisy commander: explanation vs proposal L2 at 100% of the game (difference with 95% CI,"
        " Cohen's d, t, p) per forecast horizon and ratio of guessed to stated perception noise"
        f" (default ratio {DEFAULT_NOISE_RATIO:g})",
    )
    ctx.figure(
        "noise_sweep",
        plot_noise_effect(rows),
        "Explanation minus proposal L2 at 100% (95% CI over participants) and t by noise ratio,"
        " one curve per forecast horizon",
    )
    ctx.note(
        "noise sweep (explanation vs proposal at 100%): "
        + ", ".join(
            f"horizon {r['horizon']} ratio {r['ratio']:g}: t = {_fmt(r['t'])}, p = {_fmt(r['p'])}"
            for r in rows
        )
    )
    return rows


def _fmt(value) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def _write_tables(ctx, analysis) -> None:
    rows = []
    for group, means in analysis["l2"].items():
        sds = analysis["l2_sd"][group] or [None] * len(means)
        for d, mean, sd in zip(DECILES, means, sds, strict=True):
            rows.append(
                {
                    "format": group,
                    "percent_of_game": d,
                    "l2_mean": float(mean),
                    "l2_sd": _float(sd),
                    "n": analysis["n"][group],
                }
            )
    ctx.table("l2_by_decile", rows, "Mean L2 distance between thetabar and theta* per decile")
    rows = [
        {"comparison": name, "percent_of_game": d, "t": _float(test["t"]), "p": _float(test["p"])}
        for name, tests in analysis["ttests"].items()
        for d, test in zip(DECILES, tests, strict=True)
    ]
    ctx.table(
        "ttests",
        rows,
        "Student's t-tests of L2 between formats per decile (t < 0: first format closer to theta*)",
    )
    rows = [
        {
            "format": g,
            "score": _float(analysis["score"][g]),
            "value_error": _float(analysis["value_error"][g]),
            "behavior_accuracy": _float(analysis["behavior_accuracy"][g]),
            "satisfaction": _float(analysis["satisfaction"][g]),
            "rounds": analysis["rounds"][g],
        }
        for g in analysis["l2"]
    ]
    ctx.table(
        "measures",
        rows,
        "Final score, participants' value-estimate error (L2 to "
        "thetabar), behaviour-prediction accuracy, mean satisfaction, game length",
    )


def _float(value) -> float | None:
    """A CSV cell at full precision (None stays empty)."""
    return None if value is None else float(value)


def _plot_l2(analysis):
    import matplotlib.pyplot as plt  # 0.28 s (see simulate_participant)

    fig, ax = plt.subplots(figsize=(6, 3.8))
    for group, means in analysis["l2"].items():
        sd = np.asarray(analysis["l2_sd"][group] or np.zeros(len(means)))
        se = sd / np.sqrt(analysis["n"][group])
        ax.errorbar(analysis["deciles"], means, yerr=se, marker="o", capsize=3, label=group)
    ax.set(xlabel="percent of game", ylabel="L2(thetabar, theta*)")
    ax.legend()
    fig.tight_layout()
    return fig


def _plot_measures(analysis):
    import matplotlib.pyplot as plt  # 0.28 s (see simulate_participant)

    groups = list(analysis["l2"])
    fig, axes = plt.subplots(1, 3, figsize=(9, 3))
    for ax, key, label in zip(
        axes,
        ("score", "value_error", "behavior_accuracy"),
        ("final score", "value-estimate error", "behaviour prediction accuracy"),
        strict=True,
    ):
        values = [analysis[key][g] if analysis[key][g] is not None else np.nan for g in groups]
        ax.bar(groups, values, color=["C0", "C1", "C2"][: len(groups)])
        ax.set_title(label, fontsize=9)
        ax.tick_params(axis="x", labelsize=8)
    fig.tight_layout()
    return fig


def _fit_utility(ctx, games: list[list[dict]]) -> dict:
    """Fit the utility HMM to the logged scores; compare with the scouts' prior and the truth."""
    # JAX: 1.2 s (see simulate_participant)
    from howwhy.inference.hmm import fit_utility_hmm, forward_filter
    from howwhy.models.explanation import DEFAULT_EXPLAINER
    from howwhy.studies.scout.commander import SYNTHETIC_UTILITY

    data = satisfaction_sequences(games)
    with ctx.bar(1, "fit utility HMM") as advance:
        fitted, _ = fit_utility_hmm(
            *data, seed=ctx.seed_for("hmm"), steps=400 if ctx.quick else 2000
        )
        advance()
    n_scores = int(data[3].sum())
    per_score = {
        name: float(forward_filter(params, *data)[1].sum() / n_scores)
        for name, params in (
            ("fitted", fitted),
            ("scouts_prior", DEFAULT_EXPLAINER),
            ("true_synthetic", SYNTHETIC_UTILITY),
        )
    }
    ctx.note(
        f"Utility HMM fitted to {n_scores} satisfaction scores: log-likelihood per score "
        + ", ".join(f"{k} {v:.3f}" for k, v in per_score.items())
    )
    return {"scores": n_scores, "log_likelihood_per_score": per_score, "fitted": fitted.as_dict()}


def _map_figure(ctx) -> None:
    # the scout sim and its renderer (numba, pyplot): 0.5 s (see simulate_participant)
    from howwhy.sims.scout import GameConfig, execute_round, new_game
    from howwhy.sims.scout.render import plot_map

    setup = participant_setup(0, ctx.seed_for("participants"))
    state = new_game(GameConfig(), setup["map_seed"])
    for _ in range(6):
        execute_round(state, [0, 1, 2])
    ctx.figure(
        "map",
        plot_map(state, "participant 0's map after 6 rounds (destination, device, explore)"),
        "The scouts' partial view beside the true map",
    )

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

from howwhy.studies.run.registry import study
from howwhy.studies.run.seeds import derive_rng
from howwhy.studies.scout.names import (
    COMMANDERS,
    DECILES,
    GROUPS,
    MAX_PARTICIPANTS,
    MIN_PARTICIPANTS,
    PARTICIPANTS_WHY,
    QUESTIONS,
)

QUICK_PARTICIPANTS = 10
PAPER_PARTICIPANTS = 35  # N = 35 in figure 4.6
VALUE_CONCENTRATION = 2.0  # theta*_j ~ Dirichlet(2, 2, 2, 2): varied, rarely extreme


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
    group: str, index: int, seed: int, kind: str = "boltzmann", include_forecast: bool = False
) -> list[dict]:
    """One SYNTHETIC participant's game: its round records (JSON-able)."""
    from howwhy.studies.scout.commander import SyntheticCommander
    from howwhy.studies.scout.game import play_game

    setup = participant_setup(index, seed)
    commander = SyntheticCommander(
        setup["theta_star"], setup["commander_seed"], kind=kind, question=setup["question"]
    )
    return play_game(
        commander,
        group,
        setup["theta_star"],
        setup["map_seed"],
        setup["team_seed"],
        participant=f"{group}-{index:03d}",
        question=setup["question"],
        include_forecast=include_forecast,
    )


def study_arguments(participants: int, seed: int, commander: str = "boltzmann") -> dict[str, tuple]:
    """Executor units: one per (format, participant); participant 0 keeps its forecasts."""
    if not isinstance(participants, int) or participants < MIN_PARTICIPANTS:
        raise ValueError(
            f"participants must be at least {MIN_PARTICIPANTS} per format, got {participants!r}"
        )
    if participants > MAX_PARTICIPANTS:
        raise ValueError(
            f"participants must be at most {MAX_PARTICIPANTS} per format ({PARTICIPANTS_WHY}),"
            f" got {participants}"
        )
    if commander not in COMMANDERS:
        raise ValueError(f"commander {commander!r} is not one of {', '.join(COMMANDERS)}")
    return {
        f"{group}-{index:03d}": (group, index, seed, commander, index == 0)
        for group in GROUPS
        for index in range(participants)
    }


def satisfaction_sequences(games: list[list[dict]]):
    """Padded (attributes, common_mind, scores - 1, lengths) of the rounds with a score."""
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
)
def scout_alignment(ctx):
    """Options (`howwhy scout study`; defaults under `howwhy reproduce`): ``participants`` per
    format (10 quick, 35 paper) and ``commander`` (one of ``COMMANDERS``, boltzmann)."""
    from howwhy.studies.run import atomic
    from howwhy.studies.scout.analysis import analyze, split_games, summary_json

    participants = ctx.options.get(
        "participants", QUICK_PARTICIPANTS if ctx.quick else PAPER_PARTICIPANTS
    )
    commander = ctx.options.get("commander", "boltzmann")
    seed = ctx.seed_for("participants")
    arguments = study_arguments(participants, seed, commander)
    results = ctx.units(simulate_participant, arguments, "games")
    records = [record for game in results.values() for record in game]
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
    posterior = _value_posterior(ctx, games[f"explanation-{0:03d}"])
    hmm = _fit_utility(ctx, [g for g in games.values() if g[0]["group"] != "proposal"])
    _map_figure(ctx)
    final = {g: analysis["l2"][g][-1] for g in analysis["l2"]}
    first = {g: analysis["l2"][g][0] for g in analysis["l2"]}
    test = analysis["ttests"]["explanation_vs_proposal"][-1]
    approaches = all(final[g] < first[g] for g in final)
    closer = final["explanation"] < final["proposal"]
    ctx.note(
        f"thetabar approaches theta* over the game: {'holds' if approaches else 'does not hold'}"
        f" (L2 at 10% -> 100%: "
        + ", ".join(f"{g} {first[g]:.3f} -> {final[g]:.3f}" for g in final)
        + ")"
    )
    ctx.note(
        f"explanation closer than proposal at game end: {'holds' if closer else 'does not hold'}"
        f" (t = {_fmt(test['t'])}, p = {_fmt(test['p'])}; dissertation: t = -2.64, p = .01)"
    )
    return {
        "headline": (
            f"L2 at game end: proposal {final['proposal']:.3f}, explanation "
            f"{final['explanation']:.3f}, ritualized {final['ritualized']:.3f}; explanation vs "
            f"proposal t = {_fmt(test['t'])}, p = {_fmt(test['p'])} (synthetic commanders)"
        ),
        "participants_per_format": participants,
        "commander": commander,
        **summary_json(analysis),
        "approaches_theta_star": approaches,
        "explanation_closer_at_end": closer,
        "value_posterior": posterior,
        "utility_hmm": hmm,
    }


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
                    "l2_mean": round(mean, 4),
                    "l2_sd": None if sd is None else round(sd, 4),
                    "n": analysis["n"][group],
                }
            )
    ctx.table("l2_by_decile", rows, "Mean L2 distance between thetabar and theta* per decile")
    rows = [
        {"comparison": name, "percent_of_game": d, "t": _round(test["t"]), "p": _round(test["p"])}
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
            "score": _round(analysis["score"][g]),
            "value_error": _round(analysis["value_error"][g]),
            "behavior_accuracy": _round(analysis["behavior_accuracy"][g]),
            "satisfaction": _round(analysis["satisfaction"][g]),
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


def _round(value, digits: int = 4):
    return None if value is None else round(value, digits)


def _plot_l2(analysis):
    import matplotlib.pyplot as plt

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
    import matplotlib.pyplot as plt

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


def _value_posterior(ctx, game: list[dict]) -> dict:
    """NUTS posterior over theta from one game's feedback, against thetabar and theta*."""
    from howwhy.studies.run import atomic
    from howwhy.studies.scout.posterior import value_posterior

    with ctx.bar(1, "NUTS over theta") as advance:
        result, summary, idata = value_posterior(
            game, ctx.seed_for("nuts"), num_samples=500 if ctx.quick else 1500
        )
        advance()
    atomic.write_frame(ctx.folder / "theta_posterior_summary.csv", summary)
    ctx.attach(
        "table",
        "theta_posterior_summary.csv",
        f"NUTS posterior over theta from {result['proposals']} proposals of "
        f"{result['participant']}: L2 to theta* {result['l2_posterior_mean_to_theta_star']:.3f}"
        f" (posterior mean) vs {result['l2_theta_bar_to_theta_star']:.3f} (point estimate "
        f"thetabar), max R-hat {result['max_rhat']:.3f}",
    )
    ctx.netcdf("theta_posterior", idata, "NUTS posterior over the value function theta")
    return result


def _fit_utility(ctx, games: list[list[dict]]) -> dict:
    """Fit the utility HMM to the logged scores; compare with the scouts' prior and the truth."""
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

"""The trust study of section 2.4.2 as studies: the lab protocol, synthetic and real analyses.

The pieces live beside this module: ``trust_responses`` (the participant-response CSV and its
validator), ``trust_analysis`` (the statistics, tables and figure 2.15) and
``synthetic_participants`` (a generator of labelled synthetic responses, to test the pipeline).
Here they are wired into two studies: ``trust-study-synthetic`` (registered, part of
`howwhy reproduce`: synthetic participants, their analysis, CI recovery and power) and
``trust-analysis`` (``TRUST_ANALYSIS``, run by `howwhy bottle analyze responses.csv --out DIR`:
the analysis of a lab's response file, which `howwhy reproduce` has none of).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from howwhy.studies.bottle import synthetic_participants as sp
from howwhy.studies.bottle.options import SYNTHETIC_STUDY, AnalysisOptions, SyntheticOptions
from howwhy.studies.bottle.trust_analysis import MEASURES, OUTPUT_FILES, headline, write_analysis
from howwhy.studies.bottle.trust_responses import (
    Responses,
    load_answers,
    load_responses,
    marked_csv_text,
    parse_responses,
)
from howwhy.studies.run import atomic
from howwhy.studies.run.registry import Study, study
from howwhy.studies.run.seeds import derive_seed

SYNTHETIC_FILE = "responses_synthetic.csv"

# What the synthetic run cannot supply: the closing note of the study.
LAB_CHECKLIST = (
    "To run the real study a lab needs: ethics approval and consent forms; 150+ participants "
    "randomly assigned to the 5 groups (the dissertation recruited 163 and excluded 13 who failed "
    "a haptic-panel recognition check); the stimuli of `howwhy bottle stimuli` (familiarisation "
    "videos per group, success and failure in counterbalanced order, and the panel-free "
    "prediction clips); a survey tool that shows them, asks the 0-100 trust question of figure "
    "2.13 and the 8-choice prediction question of figure 2.14 after each clip, and exports one "
    "row per answer in the participant-response CSV format; then `howwhy bottle analyze "
    "responses.csv --out DIR`."
)


def read_analysis(folder: Path) -> dict:
    """The analysis a trust study wrote into its study ``folder`` (``analysis.json``)."""
    return json.loads((Path(folder) / "analysis.json").read_text())


def participants_seed(run_seed: int) -> int:
    """The seed of the synthetic participants of a run seeded ``run_seed`` (the study's
    ``ctx.seed_for("participants")``, also used by `howwhy bottle analyze --synthetic N`
    without ``--out``, so both give the same participants)."""
    return derive_seed(run_seed, SYNTHETIC_STUDY, "participants")


def synthetic_responses(
    seed: int, participants_per_group: int, answers: dict[int, str] | None = None
) -> tuple[str, Responses]:
    """Synthetic participants' response CSV and its validated reading.

    With ``answers`` (question -> correct answer, from a stimuli's ``questions.csv``) they
    answer those questions, and the file is checked against them.
    """
    questions = sorted(answers.items()) if answers else None
    text = sp.synthetic_csv(seed, participants_per_group, questions=questions)
    return text, parse_responses(text, SYNTHETIC_FILE, answers)


def _attach_analysis(ctx, prefix: str = "") -> None:
    for name, reading in OUTPUT_FILES.items():
        if name != "analysis.json":
            ctx.attach("figure" if name.endswith(".png") else "table", name, prefix + reading)


def _synthetic_table(ctx, name: str, rows: list[dict[str, Any]], reading: str) -> None:
    """ctx.table, but the CSV itself also carries the synthetic mark."""
    atomic.write_text(ctx.folder / f"{name}.csv", marked_csv_text(rows, synthetic=True))
    ctx.attach("table", f"{name}.csv", reading)


@study(
    SYNTHETIC_STUDY,
    title="Trust-study pipeline on synthetic participants (section 2.4.2, figure 2.15)",
    chapter="chapter 2",
    synthetic=True,
    options=SyntheticOptions,
)
def trust_study_synthetic(ctx):
    """The options are ``ctx.options`` (:class:`SyntheticOptions`)."""
    per_group = ctx.options.synthetic
    questions_file = ctx.options.questions
    answers = load_answers(questions_file) if questions_file else None
    text, responses = synthetic_responses(ctx.seed_for("participants"), per_group, answers)
    atomic.write_text(ctx.folder / SYNTHETIC_FILE, text)
    analysis = write_analysis(responses, ctx.folder)
    ctx.attach("table", SYNTHETIC_FILE, "synthetic participant responses (CSV)")
    _attach_analysis(ctx)

    recovery = []
    for group, model in sp.DEFAULT_GROUP_MODELS.items():
        trust = analysis["trust"]["groups"][group]
        prediction = analysis["prediction"]["groups"][group]
        recovery.append(
            {
                "group": group,
                "generator_trust_mean": model.trust_mean,
                "estimated_trust_mean": trust["mean"],
                "trust_ci_covers": trust["ci95"][0] <= model.trust_mean <= trust["ci95"][1],
                "generator_accuracy": model.expected_accuracy,
                "estimated_accuracy": prediction["mean"],
                "accuracy_ci_covers": prediction["ci95"][0]
                <= model.expected_accuracy
                <= prediction["ci95"][1],
            }
        )
    covered = sum(r["trust_ci_covers"] + r["accuracy_ci_covers"] for r in recovery)
    _synthetic_table(
        ctx,
        "recovery",
        recovery,
        f"the 95% CIs cover the generator's own group values in {covered} of "
        f"{2 * len(recovery)} cases (a check of the pipeline, not of people)",
    )

    replications = 300 if ctx.quick else 3000
    sizes = (10, 20, 30, 50) if ctx.quick else (10, 20, 30, 40, 50, 75, 100)
    questions = (
        sorted(answers.items()) if answers else sp.prediction_questions(sp.DEFAULT_EXECUTION)
    )
    power_rows = []
    with ctx.bar(len(sizes), "power") as advance:
        for n in sizes:
            power_rows.append(sp.power(ctx.rng("power", n), questions, n, replications))
            advance()
    at_30 = next(r for r in power_rows if r["participants_per_group"] == 30)
    _synthetic_table(
        ctx,
        "power",
        power_rows,
        f"fraction of {replications} simulated studies per size with p < .05, under the "
        f"generator's assumed effects; at 30 per group: trust ANOVA "
        f"{at_30['trust_anova']:.2f}, prediction ANOVA {at_30['prediction_anova']:.2f}",
    )
    ctx.note(
        "Synthetic participants: the group effects are inputs of the generator "
        "(studies/bottle/synthetic_participants.py), so these numbers test the analysis code "
        "and size a study; they are not human results and do not test the dissertation's claims."
    )
    ctx.note(LAB_CHECKLIST)
    return {
        "headline": headline(analysis),
        "participants": analysis["participants"],
        "trust_anova": analysis["trust"]["anova"],
        "prediction_anova": analysis["prediction"]["anova"],
        "gep_vs_baseline": {m: analysis[m]["t_tests"]["gep_vs_baseline"] for m in MEASURES},
        "ci_coverage_of_generator_values": f"{covered}/{2 * len(recovery)}",
        "power_at_30_per_group": at_30,
    }


def trust_analysis(ctx):
    """The analysis of a participant-response CSV (``ctx.options``: :class:`AnalysisOptions`).
    Writes ``trust_analysis.OUTPUT_FILES`` into the study folder."""
    questions_file = ctx.options.questions
    answers = load_answers(questions_file) if questions_file else None
    responses = load_responses(Path(ctx.options.responses), answers)
    analysis = write_analysis(responses, ctx.folder)
    _attach_analysis(ctx, "SYNTHETIC participants: " if responses.synthetic else "")
    if not responses.synthetic:
        ctx.note(f"participant responses from {responses.source}")
    return {
        "headline": headline(analysis),
        "data": analysis["data"],
        "source": analysis["source"],
        "participants": analysis["participants"],
        "trust_anova": analysis["trust"]["anova"],
        "prediction_anova": analysis["prediction"]["anova"],
    }


# Not registered: `howwhy reproduce` has no response file to analyse. `howwhy bottle analyze`
# runs it through the same run-folder path (``run_study_command``).
TRUST_ANALYSIS = Study(
    "trust-analysis",
    title="Trust-study analysis of participant responses (section 2.4.2.2, figure 2.15)",
    chapter="chapter 2",
    run=trust_analysis,
    options=AnalysisOptions,
)

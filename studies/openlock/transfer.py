"""The causal learner on the human OpenLock protocol (sections 3.3.2, 3.4.1; figures 3.4, 3.5).

Six conditions x N agents (40 in the dissertation): baselines CC4 and CE4 (five 4-lever rooms
in random order) and transfers CC3-CC4, CC3-CE4, CE3-CC4, CE3-CE4 (six 3-lever rooms in random
order, then room 7), 30 attempts per room, for the full model and its two ablations. Each
agent is one unit (resumable); its room order and tie-breaking come from its own seed, shared
by the full model and the ablations so that they face the same rooms in the same order.

With ``levers`` 5 the study runs instead the baseline conditions CC5 and CE5 on this
toolkit's 5-lever rooms 12-16 (not the dissertation's; `sims.openlock.rooms`), each agent the
five rooms in random order, with the sampled learner (``space`` "sampled",
`inference.causal.sampled`): the authors' space does not enumerate there.

All numbers are from simulated agents in the simulated room (no human data ships with the
project): the study is labelled synthetic.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from howwhy.inference.causal.learners import LEARNERS, registration
from howwhy.inference.causal.names import ABLATIONS, LIKELIHOODS, SCORING, TOP_DOWN
from howwhy.inference.causal.sampled import DEFAULT_SAMPLES, check_samples
from howwhy.sims.openlock.names import CONDITIONS, FIVE_LEVER_CONDITIONS, HUMAN_ATTEMPT_LIMIT
from howwhy.studies.openlock.agents import run_agent
from howwhy.studies.openlock.comparisons import compare, test_text
from howwhy.studies.run.options import StudyOptions
from howwhy.studies.run.registry import study
from howwhy.studies.run.report import HELD_TEXT, verdict

# transfer target -> (congruent, incongruent) conditions, for the t-tests of section 3.4.1
TRANSFER_PAIRS = {"CE4": ("CE3-CE4", "CC3-CE4"), "CC4": ("CC3-CC4", "CE3-CC4")}
SPACES = tuple(LEARNERS)
LEVERS = (4, 5)  # 4: the human protocol (3- and 4-lever rooms); 5: the 5-lever baselines
FIVE_LEVER_SOLUTIONS = 4
DISSERTATION_AGENTS = 40  # per condition (section 3.3.2)
SIGNIFICANCE = 0.05  # the level of a claim that states none


def attempts_matrix(units: list[dict], condition: str) -> np.ndarray:
    """(agents, rooms) attempts of one condition's units."""
    rows = [[r["attempts"] for r in u["rooms"]] for u in units if u["condition"] == condition]
    return np.array(rows, dtype=float)


def _sd(matrix: np.ndarray) -> list[float | None]:
    if len(matrix) < 2:
        return [None] * matrix.shape[1]
    return [float(v) for v in matrix.std(axis=0, ddof=1)]


def summarise(units: list[dict]) -> dict:
    """The --json summary: baseline attempts per room (mean and SD across agents), the
    transfer room's mean and SD, and the transfer tests (`comparisons.compare`: congruent as
    ``a``, incongruent as ``b``, so t > 0 and d > 0 when the congruent group is faster)."""
    present = {u["condition"] for u in units}
    summary: dict = {"baseline": {}, "baseline_sd": {}, "transfer": {}, "transfer_sd": {}}
    for condition in ("CC4", "CE4", *FIVE_LEVER_CONDITIONS):
        if condition in present:
            matrix = attempts_matrix(units, condition)
            summary["baseline"][condition] = [float(m) for m in matrix.mean(axis=0)]
            summary["baseline_sd"][condition] = _sd(matrix)
    for condition in CONDITIONS[2:]:
        if condition in present:
            matrix = attempts_matrix(units, condition)[:, -1:]
            summary["transfer"][condition] = float(matrix.mean())
            summary["transfer_sd"][condition] = _sd(matrix)[0]
    summary["ttests"] = {
        target: compare(
            attempts_matrix(units, congruent)[:, -1], attempts_matrix(units, incongruent)[:, -1]
        )
        for target, (congruent, incongruent) in TRANSFER_PAIRS.items()
        if congruent in present and incongruent in present
    }
    return summary


def per_agent_means(units: list[dict], condition: str | None = None) -> np.ndarray:
    """Each agent's mean attempts per room (of one condition, or all), in unit order."""
    return np.array(
        [
            np.mean([r["attempts"] for r in u["rooms"]])
            for u in units
            if condition is None or u["condition"] == condition
        ]
    )


def comparisons(by_variant: dict[str, list[dict]]) -> list[dict]:
    """Every test of the study for one study seed: per variant, CE vs CC baselines (Welch, per
    agent mean attempts per room), first vs last baseline room (paired), the transfer room
    congruent vs incongruent (Student); each variant but the full model against it (paired by
    agent: the same seed, rooms and room order; mean attempts per room over every condition).
    Each row names the comparison, its groups ``a`` and ``b`` and `comparisons.compare`'s
    numbers of b against a."""
    rows = []

    def add(variant, name, a_name, a, b_name, b, **options):
        rows.append(
            {
                "variant": variant,
                "comparison": name,
                "a_name": a_name,
                "b_name": b_name,
                **compare(a, b, **options),
            }
        )

    for variant, units in by_variant.items():
        present = {u["condition"] for u in units}
        for cc, ce in (("CC4", "CE4"), ("CC5", "CE5")):
            if {cc, ce} <= present:
                add(
                    variant,
                    f"{ce} harder than {cc}",
                    cc,
                    per_agent_means(units, cc),
                    ce,
                    per_agent_means(units, ce),
                    equal_var=False,
                )
            for schema in (cc, ce):
                if schema in present:
                    matrix = attempts_matrix(units, schema)
                    add(
                        variant,
                        f"{schema} attempts fall from the first room to the last",
                        "last room",
                        matrix[:, -1],
                        "first room",
                        matrix[:, 0],
                        paired=True,
                    )
        for target, (congruent, incongruent) in TRANSFER_PAIRS.items():
            if {congruent, incongruent} <= present:
                add(
                    variant,
                    f"transfer to {target}: congruent easier than incongruent",
                    congruent,
                    attempts_matrix(units, congruent)[:, -1],
                    incongruent,
                    attempts_matrix(units, incongruent)[:, -1],
                )
    full = {(u["condition"], u["agent"]): u for u in by_variant.get("none", ())}
    for variant, units in by_variant.items():
        # the same agents (seed, rooms, room order) under both models: paired by agent
        matched = [(full[key], u) for u in units if (key := (u["condition"], u["agent"])) in full]
        if matched and variant != "none":
            full_units, variant_units = zip(*matched, strict=True)
            add(
                variant,
                f"{variant} against the full model",
                "none",
                per_agent_means(list(full_units)),
                variant,
                per_agent_means(list(variant_units)),
                paired=True,
            )
    return rows


def _named(rows: list[dict], variant: str, comparison: str) -> dict | None:
    return next(
        (r for r in rows if r["variant"] == variant and r["comparison"] == comparison), None
    )


def _groups(row: dict) -> str:
    a, b = row["a"], row["b"]
    return (
        f"{row['b_name']} {b['mean']:.2f} (SD {b['sd'] or 0:.2f}) vs {row['a_name']} "
        f"{a['mean']:.2f} (SD {a['sd'] or 0:.2f}), n = {b['n']} and {a['n']}"
    )


# the dissertation's numbers beside its claims (section 3.4.1, 3.4.1.1)
DISSERTATION = {
    "transfer to CE4: congruent easier than incongruent, p < .01": "t(79) = 3.0, p = .004",
    "transfer to CC4: no significant difference (p >= .05)": "t(79) = 0.63, p = .44",
    "top-down ablation: no transfer difference between training groups (to CE4)": (
        "t(79) = 0.8, p = .43"
    ),
    "top-down ablation: no transfer difference between training groups (to CC4)": (
        "t(79) = 0.8, p = .42"
    ),
    "bottom-up ablation: CC3 training helps CE4 more than CE3 training": "fig. 3.5d, no test",
}


def _test_row(row: dict) -> dict:
    """A `comparisons` row flattened for tests.csv."""
    low, high = row["d_ci"] or (None, None)
    return {
        "study_seed": row["study_seed"],
        "variant": row["variant"],
        "comparison": row["comparison"],
        "a": row["a_name"],
        "a_n": row["a"]["n"],
        "a_mean": row["a"]["mean"],
        "a_sd": row["a"]["sd"],
        "b": row["b_name"],
        "b_n": row["b"]["n"],
        "b_mean": row["b"]["mean"],
        "b_sd": row["b"]["sd"],
        "test": row["test"],
        "t": row["t"],
        "df": row["df"],
        "p": row["p"],
        "d": row["d"],
        "d_low": low,
        "d_high": high,
    }


def per_room_rows(by_seed: list[dict[str, list[dict]]]) -> list[dict]:
    """attempts_per_room.csv: mean and SD across agents per room, seed, variant, condition."""
    rows = []
    for k, variants in enumerate(by_seed):
        for variant, units in variants.items():
            for condition in sorted({u["condition"] for u in units}):
                matrix = attempts_matrix(units, condition)
                for room, (mean, sd) in enumerate(
                    zip(matrix.mean(axis=0), _sd(matrix), strict=True), start=1
                ):
                    rows.append(
                        {
                            "study_seed": k,
                            "variant": variant,
                            "condition": condition,
                            "room_index": room,
                            "n": len(matrix),
                            "mean": float(mean),
                            "sd": sd,
                        }
                    )
    return rows


def findings(rows: list[dict], agents: int) -> dict[str, dict]:
    """Section 3.4.1's claims on one study seed's `comparisons`: each with its verdict
    (`report.verdict`), the measured groups and the test. The text states p < .01 for the CE4
    transfer; the others state no level and are read at .05. A claim of no difference is
    assessed only at the dissertation's 40 agents per condition: fewer could not find one."""
    checks: dict[str, dict] = {}

    def check(claim, row, *, level=SIGNIFICANCE, null=False, assessable=True, sign=1):
        if row is None:
            return
        checks[claim] = {
            "holds": verdict(
                assessable=assessable,
                p=row["p"],
                level=level,
                null=null,
                direction=row["t"] is not None and sign * row["t"] > 0,
            ),
            "detail": _groups(row),
            "test": test_text(row),
        }

    powered = agents >= DISSERTATION_AGENTS
    for cc, ce, size in (("CC4", "CE4", ""), ("CC5", "CE5", " (5-lever rooms)")):
        check(f"{ce} harder than {cc}{size}", _named(rows, "none", f"{ce} harder than {cc}"))
        for schema in (cc, ce):
            name = f"{schema} attempts fall from the first room to the last"
            check(name, _named(rows, "none", name))
    check(
        "transfer to CE4: congruent easier than incongruent, p < .01",
        _named(rows, "none", "transfer to CE4: congruent easier than incongruent"),
        level=0.01,
    )
    check(
        "transfer to CC4: no significant difference (p >= .05)",
        _named(rows, "none", "transfer to CC4: congruent easier than incongruent"),
        null=True,
        assessable=powered,
    )
    for target in TRANSFER_PAIRS:
        check(
            f"top-down ablation: no transfer difference between training groups (to {target})",
            _named(rows, "top-down", f"transfer to {target}: congruent easier than incongruent"),
            null=True,
            assessable=powered,
        )
    bottom_up = _named(rows, "bottom-up", "transfer to CE4: congruent easier than incongruent")
    # fig. 3.5d: "the agent benefiting most from training in CC3" (the incongruent group faster)
    check("bottom-up ablation: CC3 training helps CE4 more than CE3 training", bottom_up, sign=-1)
    for ablation in ABLATIONS[1:]:
        check(
            f"{ablation} ablation worse than the full model",
            _named(rows, ablation, f"{ablation} against the full model"),
        )
    return checks


BASELINE_COLOURS = {"CC4": "tab:blue", "CE4": "tab:red", "CC5": "tab:green", "CE5": "tab:purple"}
TRANSFER_COLOURS = {
    "CC3-CC4": "tab:blue",
    "CE3-CC4": "tab:cyan",
    "CC3-CE4": "tab:orange",
    "CE3-CE4": "tab:red",
}


def plot_attempts(ax, units, title, colours, xlabel):
    """Mean attempts per room (± s.e.m.) of each condition in ``colours``."""
    rooms_shown = 0
    for condition, colour in colours.items():
        matrix = attempts_matrix(units, condition)
        if matrix.size == 0:
            continue
        rooms = np.arange(1, matrix.shape[1] + 1)
        rooms_shown = max(rooms_shown, len(rooms))
        sem = matrix.std(axis=0, ddof=1) / np.sqrt(len(matrix)) if len(matrix) > 1 else 0
        ax.errorbar(
            rooms,
            matrix.mean(axis=0),
            yerr=sem,
            marker="o",
            capsize=3,
            color=colour,
            label=condition,
        )
    ax.set(
        title=title,
        xlabel=xlabel,
        ylabel="attempts",
        ylim=(0, HUMAN_ATTEMPT_LIMIT),
        xticks=np.arange(1, rooms_shown + 1),
    )
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)


BASELINE_XLABEL = "room (trial) in order"
TRANSFER_XLABEL = "room (1-6 training, 7 transfer)"


def _variants(ablations, top_down: str, compare_top_down: bool) -> dict[str, tuple[str, str]]:
    """Named (ablation, top-down semantics) runs; the other semantics' full model on request."""
    variants = {a: (a, top_down) for a in ablations}
    if compare_top_down:
        other = [t for t in TOP_DOWN if t != top_down][0]
        variants[f"none (top-down {other})"] = ("none", other)
    return variants


def _unit_key(seed_index: int, variant: str, condition: str, index: int) -> str:
    name = variant.replace(" (top-down ", "-td-").replace(")", "")
    prefix = f"s{seed_index}-" if seed_index else ""  # seed 0 keeps the one-seed run's names
    return f"{prefix}{name}-{condition}-{index:03d}"


def _agent_seed(ctx, seed_index: int, condition: str, index: int) -> int:
    if seed_index == 0:
        return ctx.seed_for(condition, index)
    return ctx.seed_for("study seed", seed_index, condition, index)


def transfer_study(ctx, options: TransferOptions) -> dict:
    """Run ``options.agents`` per condition for each variant and study seed; write outputs."""
    import matplotlib.pyplot as plt  # 0.28 s; `howwhy openlock --help` imports this module

    agents, conditions, space = options.agents, options.conditions, options.space
    likelihood, top_down, scoring = options.likelihood, options.top_down, options.scoring
    study_seeds, samples = options.study_seeds, options.samples
    # "all": every ablation, and the full model under the other top-down semantics
    compare_top_down = options.ablation == "all"
    ablations = ABLATIONS if compare_top_down else (options.ablation,)
    takes = registration(space).options
    if "top_down" not in takes:
        compare_top_down = False  # a learner with one top-down prior has no other to compare
    variants = _variants(ablations, top_down, compare_top_down)
    arguments = {
        _unit_key(k, variant, condition, index): (
            condition,
            index,
            ablation,
            _agent_seed(ctx, k, condition, index),
            space,
            likelihood,
            semantics,
            scoring,
            samples,
        )
        for k in range(study_seeds)
        for variant, (ablation, semantics) in variants.items()
        for condition in conditions
        for index in range(agents)
    }
    variant_of = {
        key: variant
        for k in range(study_seeds)
        for variant in variants
        for condition in conditions
        for index in range(agents)
        for key in [_unit_key(k, variant, condition, index)]
    }
    seed_of = {
        _unit_key(k, v, c, i): k
        for k in range(study_seeds)
        for v in variants
        for c in conditions
        for i in range(agents)
    }
    units = ctx.units(run_agent, arguments, "agents")
    by_seed = [
        {
            v: [u for key, u in units.items() if variant_of[key] == v and seed_of[key] == k]
            for v in variants
        }
        for k in range(study_seeds)
    ]
    by_ablation = by_seed[0]
    rows = [
        {
            "study_seed": seed_of[key],
            "variant": variant_of[key],
            "ablation": u["ablation"],
            "top_down": u.get("top_down", top_down),
            "condition": u["condition"],
            "agent": u["agent"],
            "room_index": k + 1,
            "schema": r["schema"],
            "room": r["room"],
            "attempts": r["attempts"],
            "solutions_found": r["solutions_found"],
            "num_solutions": r["num_solutions"],
        }
        for key, u in units.items()
        for k, r in enumerate(u["rooms"])
    ]
    ctx.table(
        "attempts",
        rows,
        f"attempts per room per simulated agent ({agents} per condition, {space} space)",
    )
    summaries = {v: summarise(by_ablation[v]) for v in variants}
    tests = [
        {"study_seed": k, **row} for k, group in enumerate(by_seed) for row in comparisons(group)
    ]
    ctx.table(
        "tests",
        [_test_row(row) for row in tests],
        "every test of the study, per study seed: CE vs CC baselines (Welch), first vs last "
        "room (paired), transfer congruent vs incongruent (Student), each variant against the "
        "full model (paired by agent); n, mean and SD of both groups, t, df, p, Cohen's d "
        "(d_z paired) with its 95% CI; t > 0: group b needs more attempts",
        key=True,
    )
    ctx.table(
        "attempts_per_room",
        per_room_rows(by_seed),
        "mean and SD across agents of the attempts in each room, per study seed, variant and "
        "condition (room_index in the agent's order)",
    )
    if "none" in by_ablation:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        plot_attempts(
            axes[0], by_ablation["none"], "(a) model baseline", BASELINE_COLOURS, BASELINE_XLABEL
        )
        plot_attempts(
            axes[1], by_ablation["none"], "(c) model transfer", TRANSFER_COLOURS, TRANSFER_XLABEL
        )
        fig.tight_layout()
        ctx.figure("figure_3_4", fig, "Fig. 3.4a,c: mean attempts per room (± s.e.m.), full model")
    if any(v != "none" for v in variants):
        # one row per variant, baseline beside transfer: as wide as fig. 3.4, whatever their number
        fig, axes = plt.subplots(len(variants), 2, figsize=(10, 3.4 * len(variants)), squeeze=False)
        for row, variant in enumerate(variants):
            label = "full model" if variant == "none" else variant
            plot_attempts(
                axes[row, 0],
                by_ablation[variant],
                f"{label}: baseline",
                BASELINE_COLOURS,
                BASELINE_XLABEL,
            )
            plot_attempts(
                axes[row, 1],
                by_ablation[variant],
                f"{label}: transfer",
                TRANSFER_COLOURS,
                TRANSFER_XLABEL,
            )
        fig.tight_layout()
        ctx.figure(
            "figure_3_5",
            fig,
            "Fig. 3.5 (with fig. 3.4's full model beside it when run): each variant run "
            "(ablations, no learning, the other top-down semantics), baseline and transfer "
            "curves (± s.e.m.)",
        )
    per_seed = []
    for k, variants_units in enumerate(by_seed):
        seed_checks = findings([r for r in tests if r["study_seed"] == k], agents)
        per_seed.append(
            {
                "study_seed": k,
                "summaries": {v: summarise(variants_units[v]) for v in variants},
                "findings": {claim: c["holds"] for claim, c in seed_checks.items()},
                "details": {
                    claim: f"{c['detail']}; {c['test']}" for claim, c in seed_checks.items()
                },
            }
        )
    checks = findings([r for r in tests if r["study_seed"] == 0], agents)
    for claim, check in checks.items():
        per = [seed["findings"].get(claim) for seed in per_seed]
        counted = (
            f"; {HELD_TEXT[True][0]} on {sum(h is True for h in per)} of {len(per)} study seeds"
        )
        ctx.finding(
            claim,
            check["holds"],
            f"{check['detail']} (study seed 0){counted if study_seeds > 1 else ''}",
            dissertation=DISSERTATION.get(claim, ""),
            test=check["test"],
        )
    headline = "; ".join(f"{claim}: {HELD_TEXT[c['holds']][0]}" for claim, c in checks.items())
    return {
        "headline": headline or f"{len(units)} agents run",
        "agents": agents,
        "space": space,
        "likelihood": likelihood,
        # the options the learner takes: a learner without a choice records none
        **{k: v for k, v in (("top_down", top_down), ("scoring", scoring)) if k in takes},
        **({"samples": samples} if "samples" in takes else {}),
        "study_seeds": study_seeds,
        "summaries": summaries,
        "tests": tests,
        "findings": checks,
        "seeds": per_seed,
    }


@dataclass(frozen=True)
class TransferOptions(StudyOptions):
    """The study's options (`howwhy openlock study`, named like its flags; `howwhy reproduce`
    runs the defaults). ``ablation``: one of ``ABLATIONS``, or "all" (every variant and the full
    model under the other top-down semantics); ``space``: the causal learner
    (`inference.causal.learners.LEARNERS`; "sampled" with ``levers`` 5, else "faithful");
    ``likelihood``, ``top_down`` and ``scoring`` reach the learners that take them;
    ``study_seeds``: whole protocol repeats; ``levers``: 4, the human protocol, or 5, CC5 and
    CE5 on the 5-lever rooms; ``samples``: the sampled learner's draws per abstract schema
    (`DEFAULT_SAMPLES` for a learner that takes them)."""

    study: ClassVar[str] = "openlock-transfer"

    agents: int = DISSERTATION_AGENTS  # per condition
    conditions: tuple[str, ...] | None = None  # every condition of ``levers``
    ablation: str = "all"
    space: str | None = None
    likelihood: str = "sample"
    top_down: str = "text"
    scoring: str = "chain"
    study_seeds: int = 3
    levers: int = 4
    samples: int | None = None

    @classmethod
    def scale_defaults(cls, scale: str) -> dict[str, Any]:
        return {"agents": 16, "study_seeds": 1} if scale == "quick" else {}

    def __post_init__(self):
        name = f"{self.study} option"
        choices = (
            ("space", SPACES),
            ("likelihood", LIKELIHOODS),
            ("top_down", TOP_DOWN),
            ("scoring", SCORING),
            ("ablation", (*ABLATIONS, "all")),
            ("levers", LEVERS),
        )
        for option, allowed in choices:
            value = getattr(self, option)
            if value is not None and value not in allowed:
                raise ValueError(f"{name} {option}: {value!r} not in {allowed}")
        five = self.levers == 5
        space = self.space or ("sampled" if five else "faithful")
        conditions = tuple(self.conditions or (FIVE_LEVER_CONDITIONS if five else CONDITIONS))
        if five:
            if LEARNERS[space].max_solutions < FIVE_LEVER_SOLUTIONS:
                raise ValueError(
                    f"{name} space: {space!r} cannot enumerate the g^I of 5-lever rooms; use "
                    "'sampled' (the default with levers 5)"
                )
            wrong = [c for c in conditions if c not in FIVE_LEVER_CONDITIONS]
            if wrong:
                raise ValueError(
                    f"{name} conditions: {wrong} with levers 5 "
                    f"(the 5-lever conditions are {', '.join(FIVE_LEVER_CONDITIONS)})"
                )
        elif any(c in FIVE_LEVER_CONDITIONS for c in conditions):
            raise ValueError(
                f"{name} conditions: {list(conditions)} needs levers 5 for "
                f"{', '.join(FIVE_LEVER_CONDITIONS)}"
            )
        samples = self.samples
        if samples is not None:
            check_samples(samples, f"{name} samples")
        elif "samples" in registration(space).options:
            samples = DEFAULT_SAMPLES
        object.__setattr__(self, "space", space)
        object.__setattr__(self, "conditions", conditions)
        object.__setattr__(self, "samples", samples)


@study(
    "openlock-transfer",
    title="Causal theory induction learner on the OpenLock human protocol (simulated agents)",
    chapter="chapter 3",
    synthetic=True,
    options=TransferOptions,
)
def openlock_transfer(ctx):
    """``ctx.options``: the study's `TransferOptions`."""
    return transfer_study(ctx, ctx.options)

"""The causal learner on the human OpenLock protocol (sections 3.3.2, 3.4.1; figures 3.4, 3.5).

Six conditions x N agents (40 in the dissertation): baselines CC4 and CE4 (five 4-lever rooms
in random order) and transfers CC3-CC4, CC3-CE4, CE3-CC4, CE3-CE4 (six 3-lever rooms in random
order, then room 7), 30 attempts per room, for the full model and its two ablations. Each
agent is one unit (resumable); its room order and tie-breaking come from its own seed, shared
by the full model and the ablations so that they face the same rooms in the same order.

All numbers are from simulated agents in the simulated room (no human data ships with the
project): the study is labelled synthetic.
"""

from __future__ import annotations

import numpy as np

from howwhy.inference.causal_agent import ABLATIONS
from howwhy.sims.openlock.names import CONDITIONS, HUMAN_ATTEMPT_LIMIT
from howwhy.studies.run.registry import study

# transfer target -> (congruent, incongruent) conditions, for the t-tests of section 3.4.1
TRANSFER_PAIRS = {"CE4": ("CE3-CE4", "CC3-CE4"), "CC4": ("CC3-CC4", "CE3-CC4")}


def run_agent(condition: str, index: int, ablation: str, seed: int) -> dict:
    """One agent through its condition's rooms; JSON-able attempts per room."""
    from howwhy.inference.causal_agent import CausalAgent
    from howwhy.sims.openlock.protocol import condition_rooms, run_rooms

    rng = np.random.default_rng(seed)
    rooms = condition_rooms(condition, rng)
    agent = CausalAgent(ablation, seed=int(rng.integers(2**31)))
    results = run_rooms(agent, rooms, attempt_limit=HUMAN_ATTEMPT_LIMIT)
    return {
        "condition": condition,
        "agent": index,
        "ablation": ablation,
        "seed": seed,
        "rooms": [
            {
                "schema": r.schema,
                "room": r.room,
                "attempts": r.attempts,
                "solutions_found": r.solutions_found,
                "num_solutions": r.num_solutions,
            }
            for r in results
        ],
    }


def attempts_matrix(units: list[dict], condition: str) -> np.ndarray:
    """(agents, rooms) attempts of one condition's units."""
    rows = [[r["attempts"] for r in u["rooms"]] for u in units if u["condition"] == condition]
    return np.array(rows, dtype=float)


def _ttest_ind(a, b, equal_var: bool = True) -> tuple[float, float]:
    import warnings

    from scipy import stats

    with warnings.catch_warnings():  # identical groups (tiny runs): t is undefined, not an error
        warnings.simplefilter("ignore", RuntimeWarning)
        result = stats.ttest_ind(a, b, equal_var=equal_var)
    return float(result.statistic), float(result.pvalue)


def ttest(congruent: np.ndarray, incongruent: np.ndarray) -> dict:
    """Two-sample t-test of incongruent vs congruent attempts (t > 0: congruent easier)."""
    t, p = _ttest_ind(incongruent, congruent)
    return {
        "t": round(t, 3) if np.isfinite(t) else None,
        "df": int(len(congruent) + len(incongruent) - 2),
        "p": float(f"{p:.3g}") if np.isfinite(p) else None,  # 3 significant digits
    }


def summarise(units: list[dict]) -> dict:
    """The --json summary: baseline attempts per room, transfer-room means, t-tests."""
    present = {u["condition"] for u in units}
    summary: dict = {"baseline": {}, "transfer": {}, "ttests": {}}
    for condition in ("CC4", "CE4"):
        if condition in present:
            summary["baseline"][condition] = [
                round(float(m), 3) for m in attempts_matrix(units, condition).mean(axis=0)
            ]
    for condition in CONDITIONS[2:]:
        if condition in present:
            summary["transfer"][condition] = round(
                float(attempts_matrix(units, condition)[:, -1].mean()), 3
            )
    for target, (congruent, incongruent) in TRANSFER_PAIRS.items():
        if congruent in present and incongruent in present:
            summary["ttests"][target] = ttest(
                attempts_matrix(units, congruent)[:, -1], attempts_matrix(units, incongruent)[:, -1]
            )
    return summary


def findings(by_ablation: dict[str, list[dict]]) -> dict[str, dict]:
    """Section 3.4.1's claims, each checked on the full model: holds true/false and the numbers."""
    full = by_ablation["none"]
    checks: dict[str, dict] = {}
    present = {u["condition"] for u in full}
    if {"CC4", "CE4"} <= present:
        cc, ce = attempts_matrix(full, "CC4"), attempts_matrix(full, "CE4")
        welch_t, welch_p = _ttest_ind(ce.mean(axis=1), cc.mean(axis=1), equal_var=False)
        checks["CE4 harder than CC4"] = {
            "holds": bool(ce.mean() > cc.mean()),
            "detail": f"mean attempts per room CE4 {ce.mean():.2f} vs CC4 {cc.mean():.2f}; "
            f"Welch t {welch_t:.2f}, p {welch_p:.3g}",
        }
        checks["attempts fall over rooms"] = {
            "holds": bool(
                cc[:, -1].mean() < cc[:, 0].mean() and ce[:, -1].mean() < ce[:, 0].mean()
            ),
            "detail": f"CC4 room 1 {cc[:, 0].mean():.2f} -> room 5 {cc[:, -1].mean():.2f}; "
            f"CE4 room 1 {ce[:, 0].mean():.2f} -> room 5 {ce[:, -1].mean():.2f}",
        }
    if {"CE3-CE4", "CC3-CE4"} <= present:
        test = ttest(
            attempts_matrix(full, "CE3-CE4")[:, -1], attempts_matrix(full, "CC3-CE4")[:, -1]
        )
        checks["transfer to CE4: congruent easier than incongruent, p < .01"] = {
            "holds": test["t"] is not None and test["t"] > 0 and test["p"] < 0.01,
            "detail": f"t({test['df']}) = {test['t']}, p = {test['p']}",
        }
    if {"CC3-CC4", "CE3-CC4"} <= present:
        test = summarise(full)["ttests"]["CC4"]
        checks["transfer to CC4: no significant difference (p >= .05)"] = {
            "holds": test["p"] is not None and test["p"] >= 0.05,
            "detail": f"t({test['df']}) = {test['t']}, p = {test['p']}",
        }
    if "top-down" in by_ablation:
        tests = summarise(by_ablation["top-down"])["ttests"]
        if tests:
            checks["top-down ablation: no transfer difference between training groups"] = {
                "holds": all(t["p"] is not None and t["p"] >= 0.05 for t in tests.values()),
                "detail": "; ".join(
                    f"to {target}: t({t['df']}) = {t['t']}, p = {t['p']}"
                    for target, t in tests.items()
                ),
            }
    for ablation in ("top-down", "bottom-up"):
        if ablation in by_ablation:
            full_mean = np.mean([r["attempts"] for u in full for r in u["rooms"]])
            ablated = np.mean([r["attempts"] for u in by_ablation[ablation] for r in u["rooms"]])
            checks[f"{ablation} ablation worse than the full model"] = {
                "holds": bool(ablated > full_mean),
                "detail": f"mean attempts per room {ablated:.2f} vs full model {full_mean:.2f}",
            }
    return checks


BASELINE_COLOURS = {"CC4": "tab:blue", "CE4": "tab:red"}
TRANSFER_COLOURS = {
    "CC3-CC4": "tab:blue",
    "CE3-CC4": "tab:cyan",
    "CC3-CE4": "tab:orange",
    "CE3-CE4": "tab:red",
}


def _plot_attempts(ax, units, title, colours, xlabel):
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


def transfer_study(ctx, agents: int, conditions=CONDITIONS, ablations=ABLATIONS) -> dict:
    """Run ``agents`` per condition for each ablation through ctx's executor; write outputs."""
    import matplotlib.pyplot as plt

    arguments = {
        f"{ablation}-{condition}-{index:03d}": (
            condition,
            index,
            ablation,
            ctx.seed_for(condition, index),
        )
        for ablation in ablations
        for condition in conditions
        for index in range(agents)
    }
    units = ctx.units(run_agent, arguments, "agents")
    by_ablation = {a: [u for k, u in units.items() if u["ablation"] == a] for a in ablations}
    rows = [
        {
            "ablation": u["ablation"],
            "condition": u["condition"],
            "agent": u["agent"],
            "room_index": k + 1,
            "schema": r["schema"],
            "room": r["room"],
            "attempts": r["attempts"],
            "solutions_found": r["solutions_found"],
            "num_solutions": r["num_solutions"],
        }
        for u in units.values()
        for k, r in enumerate(u["rooms"])
    ]
    ctx.table("attempts", rows, f"attempts per room per simulated agent ({agents} per condition)")
    summaries = {a: summarise(by_ablation[a]) for a in ablations}
    if "none" in by_ablation:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        _plot_attempts(
            axes[0], by_ablation["none"], "(a) model baseline", BASELINE_COLOURS, BASELINE_XLABEL
        )
        _plot_attempts(
            axes[1], by_ablation["none"], "(c) model transfer", TRANSFER_COLOURS, TRANSFER_XLABEL
        )
        fig.tight_layout()
        ctx.figure("figure_3_4", fig, "Fig. 3.4a,c: mean attempts per room (± s.e.m.), full model")
    ablated = [a for a in ablations if a != "none"]
    if ablated:
        fig, axes = plt.subplots(len(ablated), 2, figsize=(10, 4 * len(ablated)), squeeze=False)
        for row, ablation in enumerate(ablated):
            _plot_attempts(
                axes[row, 0],
                by_ablation[ablation],
                f"{ablation} ablation: baseline",
                BASELINE_COLOURS,
                BASELINE_XLABEL,
            )
            _plot_attempts(
                axes[row, 1],
                by_ablation[ablation],
                f"{ablation} ablation: transfer",
                TRANSFER_COLOURS,
                TRANSFER_XLABEL,
            )
        fig.tight_layout()
        ctx.figure("figure_3_5", fig, "Fig. 3.5: the ablated models, baseline and transfer")
    checks = findings(by_ablation) if "none" in by_ablation else {}
    for claim, check in checks.items():
        ctx.note(f"{claim}: {'holds' if check['holds'] else 'does not hold'} ({check['detail']})")
    headline = "; ".join(f"{claim}: {'yes' if c['holds'] else 'no'}" for claim, c in checks.items())
    return {
        "headline": headline or f"{len(units)} agents run",
        "agents": agents,
        "summaries": summaries,
        "findings": checks,
    }


@study(
    "openlock-transfer",
    title="Causal theory induction learner on the OpenLock human protocol (simulated agents)",
    chapter="chapter 3",
    synthetic=True,
)
def openlock_transfer(ctx):
    """``ctx.options`` (from `howwhy openlock study`, named like its flags): ``agents``,
    ``conditions``, ``ablation`` (one; every ablation when absent)."""
    options = ctx.options
    unknown = set(options) - {"agents", "conditions", "ablation"}
    if unknown:
        raise ValueError(f"openlock-transfer options: unknown {sorted(unknown)}")
    return transfer_study(
        ctx,
        agents=options.get("agents") or (16 if ctx.quick else 40),
        conditions=tuple(options.get("conditions", CONDITIONS)),
        ablations=(options["ablation"],) if "ablation" in options else ABLATIONS,
    )

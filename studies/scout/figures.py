"""Figures of the chapter-4 study that read its result rows (the run folder's and `scout figure`).

``plot_noise_effect`` draws the noise sweep: the explanation effect on L2(thetabar, theta*) at
the game's end against the noisy commander's ratio of guessed to stated perception noise, one
curve per forecast horizon of eq. 4.1, with the 95% interval over participants as a band;
``pool_sweeps`` joins the sweeps of runs with different seeds (different participants).
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from scipy import stats

from howwhy.studies.scout.analysis import pooled_summary, row_effect


def pool_sweeps(sweeps: list[list[dict]]) -> list[dict]:
    """The ``noise_sweep`` rows of several runs joined per (horizon, ratio): L2 mean, SD and n
    of the union of their games per format (``pooled_summary``), and explanation vs proposal
    recomputed on them (``row_effect``); ``runs`` says how many runs a row joins."""
    joined: dict[tuple, list[dict]] = {}
    for rows in sweeps:
        for row in rows:
            joined.setdefault((row["horizon"], row["ratio"]), []).append(row)
    pooled = []
    for (horizon, ratio), rows in joined.items():
        row = {"horizon": horizon, "ratio": ratio, "runs": len(rows)}
        for group in ("proposal", "explanation"):
            mean, sd, n = pooled_summary(
                [(r[f"l2_{group}"], r[f"sd_{group}"], r[f"n_{group}"]) for r in rows]
            )
            row.update({f"l2_{group}": mean, f"sd_{group}": sd, f"n_{group}": n})
        effect = row_effect(row)
        pooled.append({**row, **{k: effect[k] for k in ("difference", "ci95", "d", "t", "p")}})
    return pooled


def plot_noise_effect(rows: list[dict], title: str | None = None, runs=()):
    """Left: explanation - proposal L2 at 100% with its 95% CI band; right: Student's t with
    the two-sided 5% lines. ``rows`` are the study's ``noise_sweep`` rows (``horizon``,
    ``ratio``, ``difference``, ``ci95``, ``t``, ``n_proposal``, ``n_explanation``), or
    ``pool_sweeps``' of several runs, whose own rows ``runs`` (one list per run) are then
    drawn as small dots beside the pooled curves."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.6))
    horizons = list(dict.fromkeys(row["horizon"] for row in rows))
    for colour, horizon in zip(("C0", "C3", "C2", "C1"), horizons, strict=False):
        mine = sorted((r for r in rows if r["horizon"] == horizon), key=lambda r: r["ratio"])
        ratios = [r["ratio"] for r in mine]
        label = f"horizon {horizon}" + (" rounds" if horizon != "end" else " (eq. 4.1)")
        difference = [r["difference"] for r in mine]
        low = [np.nan if r["ci95"] is None else r["ci95"][0] for r in mine]
        high = [np.nan if r["ci95"] is None else r["ci95"][1] for r in mine]
        left.plot(ratios, difference, marker="o", color=colour, label=label)
        left.fill_between(ratios, low, high, color=colour, alpha=0.2, lw=0)
        t = [np.nan if r["t"] is None else r["t"] for r in mine]
        right.plot(ratios, t, marker="o", color=colour, label=label)
        for run in runs:
            own = sorted((r for r in run if r["horizon"] == horizon), key=lambda r: r["ratio"])
            for axes, key in ((left, "difference"), (right, "t")):
                values = [np.nan if r[key] is None else r[key] for r in own]
                axes.plot([r["ratio"] for r in own], values, ".", color=colour, alpha=0.5)
    n = min((min(r["n_proposal"], r["n_explanation"]) for r in rows), default=2)
    critical = float(stats.t.ppf(0.975, max(2 * n - 2, 1)))
    ticks = sorted({r["ratio"] for r in rows})
    for axes in (left, right):
        axes.axhline(0, color="grey", lw=0.8)
        axes.set_xscale("log")
        axes.set_xticks(ticks, [f"{r:g}" for r in ticks])
        axes.minorticks_off()
        axes.set_xlabel("guessed / stated noise sd (noisy commander)")
    for line in (critical, -critical):
        right.axhline(line, color="grey", lw=0.8, ls="--")
    left.set_ylabel("L2 at 100%: explanation - proposal\n(below 0: explanation closer)")
    right.set_ylabel("t (explanation vs proposal)")
    left.legend(fontsize=8)
    left.set_title(
        "band: 95% CI over participants" + ("; dots: each seed's run" if runs else ""),
        fontsize=8,
    )
    right.set_title(f"dashed: p = .05 (two-sided, n = {n} per format)", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig

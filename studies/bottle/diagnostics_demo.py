"""Diagnostics demo: NUTS vs the exact conjugate posterior on the real OpenBottle corpus."""

from __future__ import annotations

from collections import Counter

import matplotlib.pyplot as plt
import numpy as np

from howwhy.sims.bottle.openbottle import load_sentences
from howwhy.studies.run import atomic
from howwhy.studies.run.registry import study


def sentence_posterior(counts, sentences, seed: int, samples: int):
    """NUTS over the frequencies ``pi`` of the distinct ``sentences`` seen ``counts`` times
    (2 chains, ``samples`` warm-up and draws): InferenceData whose ``pi`` and ``counts`` run
    over the dimension ``sentence``, each position labelled with its sentence."""
    # numpyro, JAX and arviz: 2 s; every study command imports this module (registry.all_studies)
    from howwhy.inference.mcmc import run_nuts
    from howwhy.models.sentence_frequencies import sentence_frequency_model

    return run_nuts(
        sentence_frequency_model,
        counts,
        seed=seed,
        num_warmup=samples,
        num_samples=samples,
        num_chains=2,
        dims={"pi": ["sentence"], "counts": ["sentence"]},
        labels={"sentence": list(sentences)},
    )[1]


@study(
    "diagnostics-demo",
    title="Sentence frequencies of the 65 real OpenBottle demonstrations: NUTS vs exact posterior",
    chapter="toolkit",
)
def diagnostics_demo(ctx):
    # arviz, numpyro and JAX: 1.6 s (see sentence_posterior)
    from howwhy.inference import diagnostics
    from howwhy.models.sentence_frequencies import exact_posterior

    corpus = Counter(" ".join(s) for s in load_sentences())
    sentences, counts = zip(*corpus.most_common(), strict=True)
    counts = np.asarray(counts)
    samples = 1000 if ctx.quick else 4000
    with ctx.bar(1, "NUTS") as advance:
        idata = sentence_posterior(counts, sentences, ctx.seed_for("nuts"), samples)
        advance()
    summary = diagnostics.summary_table(idata)
    atomic.write_frame(ctx.folder / "nuts_summary.csv", summary)
    exact_mean, exact_sd = exact_posterior(counts)
    rows = []
    for k, sentence in enumerate(sentences):
        row = summary.loc[f"pi[{k}]"]
        rows.append(
            {
                "sentence": sentence,
                "count": int(counts[k]),
                "exact_mean": float(exact_mean[k]),
                "nuts_mean": float(row["mean"]),
                "exact_sd": float(exact_sd[k]),
                "nuts_sd": float(row["sd"]),
                "r_hat": float(row["r_hat"]),
                "ess_bulk": int(row["ess_bulk"]),
            }
        )
    gap = max(abs(r["exact_mean"] - r["nuts_mean"]) for r in rows)
    check = diagnostics.check_convergence(idata)
    ctx.table(
        "posterior_vs_exact",
        rows,
        f"{len(rows)} distinct sentences; NUTS and conjugate means differ by at most {gap:.4f}",
    )
    ctx.attach(
        "table",
        "nuts_summary.csv",
        f"arviz summary: max R-hat {check.max_rhat:.3f}, min bulk ESS {check.min_ess_bulk:.0f}"
        + ("" if check.ok else f"; problems: {'; '.join(check.problems)}"),
    )
    ctx.figure("trace", diagnostics.plot_trace(idata), "Trace of pi per chain: chains overlap")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    x = np.arange(len(rows))
    ax.bar(x - 0.2, exact_mean, 0.4, yerr=exact_sd, label="exact (conjugate)")
    ax.bar(
        x + 0.2,
        [r["nuts_mean"] for r in rows],
        0.4,
        yerr=[r["nuts_sd"] for r in rows],
        label="NUTS",
    )
    ax.set(xlabel="distinct sentence (by frequency)", ylabel="posterior of pi", xticks=x)
    ax.legend()
    fig.tight_layout()
    ctx.figure("posterior_means", fig, "Posterior mean ± sd of each sentence's frequency")
    ctx.netcdf("posterior", idata, "NUTS posterior over pi (arviz InferenceData)")
    return {
        "headline": f"max |NUTS - exact| mean gap {gap:.4f}, max R-hat {check.max_rhat:.3f}",
        "distinct_sentences": len(rows),
        "max_mean_gap": gap,
        "max_rhat": check.max_rhat,
        "min_ess_bulk": check.min_ess_bulk,
        "converged": check.ok,
    }

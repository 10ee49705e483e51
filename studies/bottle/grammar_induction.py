"""Chapter 2, symbolic side, on the real OpenBottle corpus: T-AOG induction and the GEP example.

Induces the grammar of eq. 2.4 from the 65 real demonstration sentences over a range of alpha,
compares its size and leave-one-out held-out log-likelihood with the sentence-list grammar and
with the size of the authors' Java learner's grammar (17 And-nodes, 33 Or-nodes), draws the
grammars as in figure 2.6, checks the conjugate branch posterior against NUTS, and recomputes
the worked examples of figures 2.7 (symbolic prefix tree) and 2.8 (GEP cached table).
"""

from __future__ import annotations

import re

import numpy as np

from howwhy.inference.earley import EarleyParser
from howwhy.inference.induction import (
    corpus_log_likelihood,
    induce_grammar,
    leave_one_out,
    log_posterior,
    sentence_list_grammar,
    sentence_log_probability,
)
from howwhy.inference.planners import SymbolicPlanner
from howwhy.models.grammar import (
    Grammar,
    branch_counts,
    exact_branch_posterior,
    grammar_posterior_model,
)
from howwhy.sims.bottle.openbottle import DATA_DIR, load_sentences
from howwhy.studies.run import atomic
from howwhy.studies.run.registry import study
from howwhy.studies.run.report import verdict

DEFAULT_ALPHA = 1.0
ALPHAS = {"quick": (0.25, 0.5, 1.0, 2.0, 4.0), "paper": (0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)}
DEMONSTRATIONS = (5, 36, 65)  # figure 2.6 A-C (the dissertation's C panel counts 64)
FIGURE_GRAMMAR = (
    "S -> 'grasp' X [1.0]\nX -> 'push' 'twist' 'pull' [0.6] | 'pinch' 'twist' 'pull' [0.4]\n"
)
FIGURE_LABELS = ("grasp", "push", "pinch", "twist", "pull")
# Figure 2.8B as printed in the dissertation (rows t = 0..5, then the prefix row).
FIGURE_2_8 = {
    "grasp": ["0.600", "0.360", "0.036", "0.004", "3.6e-04", "3.6e-05", "0.600"],
    "grasp push": ["0.000", "0.036", "0.025", "0.005", "6.8e-04", "9.0e-05", "0.060"],
    "grasp pinch": ["0.000", "0.024", "0.101", "0.069", "0.007", "7.2e-04", "0.119"],
    "grasp push twist": ["0.000", "0.000", "0.004", "0.003", "0.005", "0.003", "0.009"],
    "grasp pinch twist": ["0.000", "0.000", "0.002", "0.010", "0.048", "0.033", "0.058"],
    "grasp push twist pull": ["0.000", "0.000", "0.000", "3.6e-04", "3.2e-04", "4.9e-04", "0.001"],
    "grasp pinch twist pull": ["0.000", "0.000", "0.000", "2.4e-04", "0.001", "0.005", "0.006"],
}


def figure_matrix() -> np.ndarray:
    """Figure 2.8A: grasp, then pinch, then twist, two frames each (0.6 against 0.1)."""
    y = np.full((6, 5), 0.1)
    y[0:2, 0] = y[2:4, 2] = y[4:6, 3] = 0.6
    return y


def printed(p: float) -> str:
    return "0.000" if p == 0 else (f"{p:.3f}" if p >= 1e-3 else f"{p:.1e}")


def reference_grammar():
    """The Java learner's grammar (jaog_grammar_reference.txt) as a Grammar over 't0'..'t9'.

    Its terminal numbering is not published, so it can be sized but not scored on the corpus.
    Returns (grammar, its own node counts).
    """
    path = DATA_DIR / "jaog_grammar_reference.txt"
    counts = {"and_nodes": 0, "or_nodes": 0, "or_nodes_with_branches": 0}
    section, start, rules = None, None, {}

    def name(i: int) -> str:  # ids below 10 are the terminals
        return f"'t{i}'" if i < 10 else f"N{i}"

    for line in path.read_text().splitlines():
        if line.startswith("StartSymbol"):
            start = int(line.split()[1])
        if line in ("Terminals", "AndNodes", "OrNodes"):
            section = line
            continue
        if section == "AndNodes":
            node, children = re.match(r"(\d+)\s+\[([\d ]*)\]", line).groups()
            rules[int(node)] = (
                f"N{node} -> {' '.join(name(int(c)) for c in children.split())} [1.0]"
            )
            counts["and_nodes"] += 1
        elif section == "OrNodes":
            node, children, weights = re.match(
                r"(\d+)\s+\[([\d ]*)\]\s+\[([\d. ]*)\]", line
            ).groups()
            weights = [float(w) for w in weights.split()]
            total = sum(weights)
            branches = [
                f"{name(int(c))} [{w / total!r}]"
                for c, w in zip(children.split(), weights, strict=True)
            ]
            rules[int(node)] = f"N{node} -> " + " | ".join(branches)
            counts["or_nodes"] += 1
            counts["or_nodes_with_branches"] += len(branches) > 1
    order = [start] + [n for n in rules if n != start]
    return Grammar.from_string("\n".join(rules[n] for n in order), str(path)), counts


def alpha_unit(alpha: float) -> dict:
    """Induce at ``alpha`` from all 65 sentences, and leave-one-out held-out log-likelihoods."""
    corpus = load_sentences()
    result = induce_grammar(corpus, alpha)
    held_out = leave_one_out(corpus, alpha)
    return {
        "alpha": alpha,
        "grammar": result.grammar.to_string(),
        "fragments": len(result.steps),
        **result.summary(corpus)["induced"],
        "loo_total": held_out["total"],
        "loo_mean": held_out["mean"],
        "loo_zero_probability": held_out["zero_probability"],
        "loo_mean_over_generated": held_out["mean_over_generated"],
        "loo_per_sentence": held_out["per_sentence"],
    }


def branch_posterior(grammar, counts, seed: int, warmup: int, samples: int):
    """NUTS on eq. 2.4 over the branch probabilities of ``grammar``'s Or-nodes (``counts``:
    ``branch_counts(grammar, corpus)``; 2 chains): InferenceData in which ``theta_k`` runs over
    the dimension ``<or-node>_branch``, each position labelled with its rule."""
    # numpyro, JAX and arviz: 2 s; every study command imports this module (registry.all_studies)
    from howwhy.inference.mcmc import run_nuts

    dims = {f"theta_{k}": [f"{name}_branch"] for k, name in enumerate(counts.or_nodes)}
    # numpyro stores each factor as an empty observation: name its (zero-length) axis too
    dims.update(
        {site: ["factor"] for site in ["size_prior", *(f"parses_{n}" for n in counts.or_nodes)]}
    )
    labels = {
        f"{name}_branch": [str(grammar.rules[i]).split(" [")[0] for i in indices]
        for name, indices in zip(counts.or_nodes, counts.rule_indices, strict=True)
    }
    return run_nuts(
        grammar_posterior_model,
        counts,
        grammar.size,
        DEFAULT_ALPHA,
        seed=seed,
        num_warmup=warmup,
        num_samples=samples,
        num_chains=2,
        dims=dims,
        labels=labels,
    )[1]


def _finite(x: float):
    return float(x) if np.isfinite(x) else str(x)  # full precision; "-inf" for no parse


@study(
    "grammar-induction",
    title="T-AOG induced from the 65 real OpenBottle demonstrations; GEP worked example",
    chapter="chapter 2",
)
def grammar_induction(ctx):
    # arviz and JAX 1.5 s, numba 0.1 s, pyplot 0.25 s: paid by every study command
    # (registry.all_studies) and by each worker spawned for alpha_unit, were they at the top
    import matplotlib.pyplot as plt

    from howwhy.inference import diagnostics
    from howwhy.inference.gep import GeneralizedEarleyParser
    from howwhy.studies.bottle.grammar_figure import grammar_figure

    corpus = load_sentences()
    alphas = ALPHAS[ctx.scale]
    units = ctx.units(alpha_unit, {f"alpha-{a:g}": (a,) for a in alphas}, "induce per alpha")
    chosen = units[f"alpha-{DEFAULT_ALPHA:g}"]
    induced = Grammar.from_string(chosen["grammar"], "induced")
    listing = sentence_list_grammar(corpus)
    listing_loo = leave_one_out(corpus, learn=sentence_list_grammar)
    reference, reference_counts = reference_grammar()
    parser = EarleyParser(induced)
    generated = sum(sentence_log_probability(parser, s) > -np.inf for s in corpus)
    induced_log_likelihood = corpus_log_likelihood(induced, corpus, parser)

    # ----- sizes and fit beside the sentence list and the Java learner ----------------------
    rows = []
    for label, grammar, loo, log_likelihood in (
        (
            "sentence list (start of the search)",
            listing,
            listing_loo,
            corpus_log_likelihood(listing, corpus),
        ),
        (f"induced, alpha {DEFAULT_ALPHA:g} (shipped)", induced, chosen, induced_log_likelihood),
    ):
        counts = grammar.node_counts()
        mean = loo["mean"] if "mean" in loo else loo["loo_mean"]
        zero = loo["zero_probability"] if "zero_probability" in loo else loo["loo_zero_probability"]
        rows.append(
            {
                "grammar": label,
                "and_nodes": counts["and_nodes"],
                "or_nodes": counts["or_nodes"],
                "description_length": grammar.size,
                "log_likelihood": log_likelihood,
                "log_posterior": log_posterior(grammar.size, log_likelihood, DEFAULT_ALPHA),
                "loo_mean_log_likelihood": _finite(mean),
                "loo_zero_probability": zero,
            }
        )
    rows.append(
        {
            "grammar": "authors' Java learner (reference file)",
            "and_nodes": reference_counts["and_nodes"],
            "or_nodes": reference_counts["or_nodes"],
            "description_length": reference.size,
            "log_likelihood": "n/a (terminal ids unpublished)",
            "log_posterior": "n/a",
            "loo_mean_log_likelihood": "n/a",
            "loo_zero_probability": "n/a",
        }
    )
    ctx.table(
        "grammars",
        rows,
        f"Induced grammar: |G| {induced.size:g} ({rows[1]['and_nodes']} And, "
        f"{rows[1]['or_nodes']} Or) vs sentence list {listing.size:g} and the Java learner's "
        f"{reference.size:g} under the same description length "
        f"({reference_counts['and_nodes']} And, {reference_counts['or_nodes']} Or-nodes, "
        f"{reference_counts['or_nodes_with_branches']} with more than one branch; "
        "single-branch Or-nodes are unit rules here)",
    )

    # ----- alpha sweep ------------------------------------------------------------------------
    sweep = [
        {
            "alpha": u["alpha"],
            "description_length": u["size"],
            "and_nodes": u["and_nodes"],
            "or_nodes": u["or_nodes"],
            "fragments": u["fragments"],
            "log_likelihood": u["log_likelihood"],
            "log_posterior": u["log_posterior"],
            "loo_mean": _finite(u["loo_mean"]),
            "loo_zero_probability": u["loo_zero_probability"],
            "loo_mean_over_generated": _finite(u["loo_mean_over_generated"]),
        }
        for u in units.values()
    ]
    ctx.table(
        "alpha_sweep",
        sweep,
        "Larger alpha buys a smaller grammar with a lower training likelihood; leave-one-out "
        "counts how many held-out demonstrations each grammar cannot generate",
    )
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.4))
    left.plot(alphas, [u["size"] for u in units.values()], "o-", label="induced")
    left.axhline(listing.size, color="0.5", ls="--", label="sentence list")
    left.axhline(reference.size, color="firebrick", ls=":", label="Java learner")
    left.set(xscale="log", xlabel="alpha", ylabel="|G| (description length)")
    left.legend(fontsize=8)
    right.plot(alphas, [u["loo_mean_over_generated"] for u in units.values()], "o-")
    for a, u in zip(alphas, units.values(), strict=True):
        right.annotate(
            f"{u['loo_zero_probability']} zero",
            (a, u["loo_mean_over_generated"]),
            fontsize=7,
            textcoords="offset points",
            xytext=(0, 5),
        )
    right.set(xscale="log", xlabel="alpha", ylabel="held-out log p(x|G)\n(generated sentences)")
    for axis in (left, right):
        axis.set_xticks(alphas, [f"{a:g}" for a in alphas])
        axis.minorticks_off()
    fig.suptitle("T-AOG induction on the 65 real OpenBottle sentences", fontsize=10)
    fig.tight_layout()
    ctx.figure("alpha_sweep", fig, "Grammar size and leave-one-out fit against alpha")

    # ----- held-out sentences -------------------------------------------------------------
    distinct = {}
    for sentence, induced_value, listing_value in zip(
        corpus, chosen["loo_per_sentence"], listing_loo["per_sentence"], strict=True
    ):
        row = distinct.setdefault(" ".join(sentence), {"sentence": " ".join(sentence), "count": 0})
        row["count"] += 1
        row["held_out_log_p_induced"] = _finite(induced_value)
        row["held_out_log_p_sentence_list"] = _finite(listing_value)
    ctx.table(
        "held_out",
        sorted(distinct.values(), key=lambda r: -r["count"]),
        "Each distinct demonstration's probability under the grammar learned without it "
        "(one occurrence left out)",
    )

    # ----- figure 2.6: grammars from 5, 36 and all demonstrations ---------------------------
    growth = []
    most_common = max(set(corpus), key=corpus.count)
    for n in DEMONSTRATIONS:
        grammar = induce_grammar(corpus[:n], DEFAULT_ALPHA).grammar
        growth.append(
            {"demonstrations": n, "description_length": grammar.size, **grammar.node_counts()}
        )
        last = n == DEMONSTRATIONS[-1]
        fig = grammar_figure(
            grammar,
            title=f"induced from the first {n} demonstrations",
            highlight=most_common if last else None,
        )
        reading = f"Figure 2.6: the T-AOG induced from {n} real demonstrations"
        if last:
            reading += "; red: the parse graph of the most common demonstration, numbered in order"
        ctx.figure(f"grammar_{n}_demonstrations", fig, reading)
    ctx.table("demonstrations", growth, "Grammar size as demonstrations accumulate (fig. 2.6)")
    atomic.write_text(ctx.folder / "openbottle.pcfg", induced.to_string())
    ctx.attach("grammar", "openbottle.pcfg", "The induced grammar in NLTK PCFG format")

    # ----- branch posterior: conjugate closed form against NUTS --------------------------------
    counts = branch_counts(induced, corpus)
    means, sds, _ = exact_branch_posterior(counts)
    # Compilation dominates NUTS here; 800 draws per chain keep bulk and tail ESS above 400.
    warmup, samples = (400, 800) if ctx.quick else (2000, 3000)
    with ctx.bar(1, "NUTS over Or-node branches") as advance:
        idata = branch_posterior(induced, counts, ctx.seed_for("nuts"), warmup, samples)
        advance()
    summary = diagnostics.summary_table(idata)
    atomic.write_frame(ctx.folder / "nuts_summary.csv", summary)
    posterior_rows = []
    for k, name in enumerate(counts.or_nodes):
        for b, index in enumerate(counts.rule_indices[k]):
            row = summary.loc[f"theta_{k}[{b}]"]
            posterior_rows.append(
                {
                    "or_node": name,
                    "branch": str(induced.rules[index]).split(" [")[0],
                    "parse_count": int(counts.counts[k][b]),
                    "exact_mean": float(means[k][b]),
                    "nuts_mean": float(row["mean"]),
                    "exact_sd": float(sds[k][b]),
                    "nuts_sd": float(row["sd"]),
                    "r_hat": float(row["r_hat"]),
                }
            )
    gap = max(abs(r["exact_mean"] - r["nuts_mean"]) for r in posterior_rows)
    check = diagnostics.check_convergence(idata)
    ctx.table(
        "branch_posterior",
        posterior_rows,
        f"Dirichlet(1 + parse counts) per Or-node against NUTS on eq. 2.4: mean gap "
        f"{gap:.4f}, max R-hat {check.max_rhat:.3f}, min tail ESS {check.min_ess_tail:.0f}"
        + ("" if check.ok else f"; flagged: {'; '.join(check.problems)}"),
    )
    ctx.netcdf("branch_posterior", idata, "NUTS posterior over the Or-node branch probabilities")

    # ----- figures 2.7 and 2.8: the worked examples ----------------------------------------
    example = Grammar.from_string(FIGURE_GRAMMAR, "figure 2.8 grammar")
    tree = SymbolicPlanner(example).prefix_tree()
    ctx.figure(
        "figure_2_7_prefix_tree",
        tree.figure(highlight=("grasp", "push", "twist", "pull")),
        "Figure 2.7B: grammar prefix tree; grasp push twist pull is the most probable "
        "sentence (0.6)",
    )
    result = GeneralizedEarleyParser(example).parse(figure_matrix(), FIGURE_LABELS, exhaustive=True)
    table, matches, cells = [], 0, 0
    for t in range(7):
        row = {"time_step": t if t < 6 else "prefix", "epsilon": "0.000" if t < 6 else "1.000"}
        for prefix, expected in FIGURE_2_8.items():
            value = (
                result.parsing_probability[prefix][t]
                if t < 6
                else result.prefix_probability[prefix]
            )
            row[prefix] = printed(value)
            matches += printed(value) == expected[t]
            cells += 1
        table.append(row)
    ctx.table(
        "gep_figure_2_8",
        table,
        f"Figure 2.8B recomputed (the figure's own worked example, not demonstration data): "
        f"{matches} of {cells} printed cells match; best parse "
        f"{' '.join(result.best)} {result.probability:.3f}",
    )
    ctx.finding(
        "GEP on figure 2.8's worked example gives the figure's table",
        verdict(passed=matches == cells),
        f"{matches} of {cells} printed cells match",
        dissertation="figure 2.8B",
        test="every printed cell equal to the figure's, at its printed precision",
    )
    ctx.figure(
        "figure_2_8_gep_tree",
        result.prefix_tree().figure(highlight=result.best),
        "Figure 2.8C: GEP prefix tree with prefix and parsing probabilities",
    )
    ctx.note(
        "Figure 2.8's caption names the best label 'grasp, pinch, pull'; its own table and the "
        "GEP recursions give 'grasp pinch twist' (0.033), a prefix, since the six frames end "
        "before pull."
    )
    held_mean = chosen["loo_mean_over_generated"]
    return {
        "headline": (
            f"induced |G| {induced.size:g} ({rows[1]['and_nodes']} And, {rows[1]['or_nodes']} Or) "
            f"vs sentence list {listing.size:g}, Java learner {reference.size:g} "
            f"(17 And, 33 Or); held-out: {chosen['loo_zero_probability']}/65 ungenerated "
            f"(sentence list {listing_loo['zero_probability']}/65); figure 2.8 "
            f"{matches}/{cells} cells"
        ),
        "alpha": DEFAULT_ALPHA,
        "induced_size": induced.size,
        "induced_nodes": induced.node_counts(),
        "sentence_list_size": listing.size,
        "reference_size": reference.size,
        "reference_nodes": reference_counts,
        "corpus_sentences_generated": int(generated),
        "log_likelihood": induced_log_likelihood,
        "loo_mean_over_generated": held_mean,
        "loo_zero_probability": chosen["loo_zero_probability"],
        "sentence_list_loo_zero_probability": listing_loo["zero_probability"],
        "sentence_list_loo_mean_over_generated": listing_loo["mean_over_generated"],
        "nuts_mean_gap": gap,
        "nuts_converged": check.ok,
        "figure_2_8_cells_matching": matches,
        "figure_2_8_cells": cells,
        "figure_2_8_best": list(result.best),
        "figure_2_8_best_probability": result.probability,
    }

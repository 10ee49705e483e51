"""models.grammar: the PCFG file format, validation, size, likelihood and the eq. 2.4 posterior."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from test_grammar_helpers import FIGURE_2_8, finite_grammars, language

from howwhy.inference.earley import EarleyParser
from howwhy.inference.induction import corpus_log_likelihood, log_posterior
from howwhy.models.grammar import (
    END,
    Grammar,
    GrammarError,
    branch_counts,
    exact_branch_posterior,
    grammar_posterior_model,
    load_bottle_grammar,
)
from howwhy.sims.bottle.openbottle import load_sentences
from howwhy.studies.bottle.grammar_figure import grammar_figure


def test_reads_the_figure_grammar():
    g = Grammar.from_string(FIGURE_2_8)
    assert g.start == "S"
    assert g.terminals == ("grasp", "push", "twist", "pull", "pinch")
    assert g.nonterminals == ("S", "X")
    assert g.or_nodes == ("X",)
    # 2 + 3 + 3 And-children, 2 Or-branches
    assert g.size == 10
    assert g.node_counts() == {"and_nodes": 3, "or_nodes": 1, "terminals": 5, "rules": 3}
    assert g.description_length(and_cost=2.0, or_cost=0.5) == 17


def test_round_trips_through_text():
    g = Grammar.from_string(FIGURE_2_8)
    again = Grammar.from_string(g.to_string())
    assert again == g
    assert [r.probability for r in again.rules] == [1.0, 0.6, 0.4]


def test_comments_continuations_and_double_quotes():
    g = Grammar.from_string(
        "# a comment\nS -> \"a\" B [0.5]  # trailing\n   | 'b' [0.5]\nB -> 'c' [1.0]\n"
    )
    assert [r.rhs for r in g.rules_for("S")] == [("a", "B"), ("b",)]


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("S -> 'a' X [1.0]", ":1: unknown symbol 'X'"),
        ("S -> 'a' [0.5] | 'b' [0.4]", ":1: probabilities of S's alternatives sum to 0.9"),
        ("S -> 'a' [1.0]\nS -> 'b' [0.2]", ":1: probabilities of S's alternatives sum to 1.2"),
        ("S -> 'a' [-0.5] | 'b' [1.5]", ":1: probability [-0.5] must be in [0, 1]"),
        ("S -> 'a' [1.0]\nT -> 'b' 'a'", ":2: alternative of T has no [probability]"),
        ("S -> 'a' [1.0]\nT -> 'b' [1.0]", ":2: T is unreachable"),
        ("S -> 'a' [0.5] | T [0.5]\nT -> T 'b' [1.0]", ":2: T generates no finite sentence"),
        ("S -> [1.0]", ":1: empty right side"),
        ("S -> 'a' [x]", ":1: probability [x] is not a number"),
        ("'S' -> 'a' [1.0]", ":1: expected 'Nonterminal -> ...'"),
        ("S -> 'a' [1.0] -> 'b'", ":1: a second '->'"),
        ("S -> S S [0.7] | 'a' [0.3]", "inconsistent grammar"),
        ("S -> '<end>' [1.0]", ":1: terminal '<end>' is not allowed"),
        ("", "no rules"),
    ],
)
def test_invalid_grammars_name_the_line(text, fragment):
    with pytest.raises(GrammarError) as error:
        Grammar.from_string(text, source="g.pcfg")
    assert fragment in str(error.value)
    assert str(error.value).startswith("g.pcfg")
    assert isinstance(error.value, ValueError)


def test_from_file_names_the_path(tmp_path):
    path = tmp_path / "bad.pcfg"
    path.write_text("S -> 'a' [1.0]\nS -> Y [0.0]\n")
    with pytest.raises(GrammarError, match=r"bad\.pcfg:2: unknown symbol 'Y'"):
        Grammar.from_file(path)
    with pytest.raises(GrammarError, match="cannot read"):
        Grammar.from_file(tmp_path / "missing.pcfg")


def test_sentence_probability_sums_derivations_and_unit_cycles():
    # S -> S 'a' | B | 'b'; B -> S | 'c': sentences (b|c) a^n, with a unit cycle S -> B -> S.
    g = Grammar.from_string("S -> S 'a' [0.3] | B [0.5] | 'b' [0.2]\nB -> S [0.4] | 'c' [0.6]")
    # p(b) = 0.2 / (1 - 0.5 * 0.4) * (1 - q) with q the left-recursion share: solve exactly.
    # Let s(x) = p(S => x): s(b) = 0.2 + 0.2 s(b)  (through S -> B -> S), so s(b) = 0.25.
    assert EarleyParser(g).sentence_probability(("b",)) == pytest.approx(0.25)
    assert EarleyParser(g).sentence_probability(("c",)) == pytest.approx(0.5 * 0.6 / 0.8)
    # s(b a) = 0.3 s(b) + 0.2 s(b a)  ->  s(b a) = 0.3 * 0.25 / 0.8
    assert EarleyParser(g).sentence_probability(("b", "a")) == pytest.approx(0.3 * 0.25 / 0.8)
    assert EarleyParser(g).sentence_probability(("a",)) == 0.0


@settings(max_examples=40, deadline=None)
@given(finite_grammars())
def test_sentence_probabilities_match_enumeration(grammar):
    for sentence, p in language(grammar).items():
        assert EarleyParser(grammar).sentence_probability(sentence) == pytest.approx(p, rel=1e-9)
    assert sum(language(grammar).values()) == pytest.approx(1.0)


def test_viterbi_counts_and_log_posterior():
    g = Grammar.from_string(FIGURE_2_8)
    corpus = ["grasp push twist pull"] * 3 + ["grasp pinch twist pull"]
    assert g.rule_counts(corpus).tolist() == [4, 3, 1]
    expected = 3 * math.log(0.6) + math.log(0.4)
    assert corpus_log_likelihood(g, corpus) == pytest.approx(expected)
    assert log_posterior(g.size, expected, alpha=2.0) == pytest.approx(expected - 20.0)
    assert corpus_log_likelihood(g, ["grasp twist"]) == -math.inf
    assert corpus_log_likelihood(g, ["grasp open"]) == -math.inf  # 'open' is no terminal
    with pytest.raises(GrammarError, match="ungrammatical"):
        g.viterbi_rule_counts(("grasp", "twist"))


def test_posterior_model_declares_eq_2_4():
    from numpyro.infer.util import log_density

    g = Grammar.from_string(FIGURE_2_8)
    corpus = ["grasp push twist pull"] * 3 + ["grasp pinch twist pull"]
    theta = np.array([0.7, 0.3])
    log_joint, _ = log_density(
        grammar_posterior_model, (branch_counts(g, corpus), g.size, 2.0), {}, {"theta_0": theta}
    )
    # Dirichlet(1, 1) density is 1; size prior -2 * 10; parse counts 3 and 1
    assert float(log_joint) == pytest.approx(-20.0 + 3 * math.log(0.7) + math.log(0.3), rel=1e-5)
    same, _ = log_density(g.posterior_model(corpus, 2.0), (), {}, {"theta_0": theta})
    assert float(same) == pytest.approx(float(log_joint))


def test_exact_branch_posterior_and_map():
    g = Grammar.from_string(FIGURE_2_8)
    corpus = ["grasp push twist pull"] * 3 + ["grasp pinch twist pull"]
    counts = branch_counts(g, corpus)
    means, sds, maps = exact_branch_posterior(counts, concentration=2.0)
    assert means[0] == pytest.approx([5 / 8, 3 / 8])
    assert maps[0] == pytest.approx([4 / 6, 2 / 6])
    assert sds[0][0] == pytest.approx(math.sqrt(5 / 8 * 3 / 8 / 9))


def test_nuts_agrees_with_the_conjugate_posterior():
    from howwhy.inference.diagnostics import summary_table
    from howwhy.inference.mcmc import run_nuts

    g = Grammar.from_string(FIGURE_2_8)
    corpus = ["grasp push twist pull"] * 7 + ["grasp pinch twist pull"] * 3
    counts = branch_counts(g, corpus)
    _, idata = run_nuts(
        g.posterior_model(corpus, alpha=1.0), seed=1, num_warmup=400, num_samples=1000, num_chains=2
    )
    summary = summary_table(idata)
    means, sds, _ = exact_branch_posterior(counts)
    for k in range(2):
        row = summary.loc[f"theta_0[{k}]"]
        assert row["mean"] == pytest.approx(means[0][k], abs=0.02)
        assert row["sd"] == pytest.approx(sds[0][k], abs=0.02)
        assert row["r_hat"] < 1.02


def test_shipped_bottle_grammar_is_the_induced_one():
    from howwhy.inference.induction import induce_grammar, sentence_list_grammar

    corpus = load_sentences()
    shipped = load_bottle_grammar()
    assert shipped == induce_grammar(corpus, alpha=1.0).grammar
    assert all(EarleyParser(shipped).sentence_probability(s) > 0 for s in corpus)
    assert shipped.size < sentence_list_grammar(corpus).size
    assert set(shipped.terminals) == {w for s in corpus for w in s}
    assert END not in shipped.terminals


def test_figure_draws_and_or_nodes():
    import matplotlib.pyplot as plt

    fig = grammar_figure(load_bottle_grammar(), title="bottle")
    labels = {t.get_text() for t in fig.axes[0].texts}
    assert {"S", "approach", "pull", "0.49"} <= labels
    assert "And-nodes" in fig.axes[0].get_title()
    # the report shows it at 80% of its width or more: at 110 dpi it fits 1,216 / 0.8 px
    assert fig.get_size_inches()[0] * 110 <= 1216 / 0.8
    plt.close(fig)


def test_parse_graph_highlight():
    import matplotlib.pyplot as plt

    g = load_bottle_grammar()
    sentence = "approach grasp twist ungrasp move grasp twist pull".split()
    used, leaves = g.viterbi_derivation(sentence)
    assert [g.rules[r].rhs[p] for r, p in leaves] == sentence
    assert g.viterbi_rule_counts(sentence).sum() == len(used)
    fig = grammar_figure(g, highlight=sentence)
    numbers = [t.get_text() for t in fig.axes[0].texts if t.get_color() == "red"]
    assert sorted(int(n) for text in numbers for n in text.split(",")) == list(range(1, 9))
    plt.close(fig)
    with pytest.raises(GrammarError, match="ungrammatical"):
        grammar_figure(g, highlight=["pull"])


# ----- issue 14: whitespace in terminals, rounding tolerance, NLTK's file format -----------------
def test_a_terminal_with_whitespace_is_refused_with_its_line():
    # GEP output keys join a prefix's symbols with spaces: 'a b' would collide with a, b.
    with pytest.raises(GrammarError, match=r"^g\.pcfg:2: terminal 'a b' contains whitespace"):
        Grammar.from_string("S -> 'a' X [1.0]\nX -> 'a b' [0.5] | 'c' [0.5]", source="g.pcfg")
    with pytest.raises(GrammarError, match="contains whitespace"):
        Grammar.from_string('S -> "tab\there" [1.0]')
    from howwhy.models.grammar import Rule

    with pytest.raises(GrammarError, match="terminal 'x y' contains whitespace"):
        Grammar([Rule("S", ("x y",), (True,), 1.0)])


def test_sums_within_the_tolerance_are_renormalised_and_reported():
    # NLTK writes probabilities with %g (6 digits): three equal alternatives sum to 0.999999
    g = Grammar.from_string("S -> 'a' [0.333333] | 'b' [0.333333] | 'c' [0.333333]")
    assert [name for name, _ in g.renormalized] == ["S"]
    assert g.renormalized[0][1] == pytest.approx(0.999999)
    assert math.fsum(r.probability for r in g.rules) == pytest.approx(1.0, abs=1e-15)
    assert g.rules[0].probability == pytest.approx(1 / 3, abs=1e-15)
    # exact sums (up to float rounding) are left alone and not reported
    assert Grammar.from_string(FIGURE_2_8).renormalized == ()
    assert Grammar.from_string("S -> 'a' [0.1] | 'b' [0.2] | 'c' [0.7]").renormalized == ()
    # beyond the tolerance: refused as before, the message says how to opt in
    with pytest.raises(GrammarError, match=r"sum to 0\.9, not 1 \(tolerance 0\.01; renormalize"):
        Grammar.from_string("S -> 'a' [0.5] | 'b' [0.4]")
    # a smaller tolerance is a parameter; renormalize=True takes any positive sum
    with pytest.raises(GrammarError, match="tolerance 1e-07"):
        Grammar.from_string("S -> 'a' [0.333333] | 'b' [0.333333] | 'c' [0.333333]", tolerance=1e-7)
    loose = Grammar.from_string("S -> 'a' [0.5] | T [0.4]\nT -> 'c' [1.0]", renormalize=True)
    assert loose.renormalized == (("S", pytest.approx(0.9)),)
    assert [r.probability for r in loose.rules_for("S")] == pytest.approx([5 / 9, 4 / 9])
    with pytest.raises(GrammarError, match="sum to 0, cannot renormalise"):
        Grammar.from_string("S -> 'a' [0.0] | 'b' [0.0]", renormalize=True)
    with pytest.raises(ValueError, match="tolerance must be a number in"):
        Grammar.from_string(FIGURE_2_8, tolerance=-1)


def test_grammars_that_nltk_accepts_load():
    # NLTK's PCFG accepts sums within PCFG.EPSILON = 0.01 of 1 (nltk/grammar.py), and at the
    # bound when float addition lands inside it: 0.13 + 0.46 + 0.40 = 0.9900000000000001
    g = Grammar.from_string("S -> 'a' [0.6] | 'b' [0.395]")
    assert g.renormalized == (("S", pytest.approx(0.995)),)
    assert Grammar.from_string("S -> 'a' [0.13] | 'b' [0.46] | 'c' [0.40]").renormalized
    with pytest.raises(GrammarError, match="sum to 0.985,"):
        Grammar.from_string("S -> 'a' [0.6] | 'b' [0.385]")
    # NLTK's toy_pcfg2 style: one alternative per line, leading-dot probabilities
    toy = Grammar.from_string(
        "S -> NP VP [1.0]\nVP -> V NP [.59]\nVP -> V [.40]\nVP -> VP PP [.01]\n"
        "NP -> Det N [.41]\nNP -> Name [.28]\nNP -> NP PP [.31]\nPP -> P NP [1.0]\n"
        "V -> 'saw' [.21]\nV -> 'ate' [.51]\nV -> 'ran' [.28]\nN -> 'boy' [.11]\n"
        "N -> 'cookie' [.12]\nN -> 'table' [.13]\nN -> 'telescope' [.14]\nN -> 'hill' [.5]\n"
        "Name -> 'Jack' [.52]\nName -> 'Bob' [.48]\nP -> 'with' [.61]\nP -> 'under' [.39]\n"
        "Det -> 'the' [.41]\nDet -> 'a' [.31]\nDet -> 'my' [.28]\n"
    )
    assert EarleyParser(toy).sentence_probability("Jack saw Bob".split()) > 0
    # NLTK's %start directive, backslash continuations and nonterminal names (/, ^, digits)
    g = Grammar.from_string(
        "# comment\nVP/NP -> 'x' [1.0]\n%start S^1  # not the first rule\n"
        "S^1 -> 'a' \\\n   VP/NP [0.5] | 2B [0.5]\n2B -> 'b' [1.0]\n"
    )
    assert g.start == "S^1" and g.nonterminals == ("VP/NP", "S^1", "2B")
    assert EarleyParser(g).sentence_probability(("a", "x")) == pytest.approx(0.5)
    again = Grammar.from_string(g.to_string())
    assert again == g and again.start == "S^1"
    with pytest.raises(GrammarError, match=r":1: %start names no rule's left side \('T'\)"):
        Grammar.from_string("%start T\nS -> 'a' [1.0]", source="g.pcfg")
    with pytest.raises(GrammarError, match=r":2: unknown directive '%begin S'"):
        Grammar.from_string("S -> 'a' [1.0]\n%begin S", source="g.pcfg")


def test_cli_prefix_on_a_10000_word_sentence(tmp_path, capsys):
    # issue 15 item 1: no underflow, no RecursionError; log keys beside the linear ones
    import json

    from howwhy.studies.cli.main import main

    grammar = tmp_path / "g.pcfg"
    grammar.write_text("S -> S 'a' [0.4] | 'b' [0.6]\n")
    n = 9_999
    sentence = " ".join(["b"] + ["a"] * n)
    args = ["grammar", "prefix", "--grammar", str(grammar), "--sentence", sentence, "--json"]
    assert main(args) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["prefix_probability"] == 0.0 and payload["sentence_probability"] == 0.0
    assert payload["log_prefix_probability"] == pytest.approx(n * math.log(0.4), rel=1e-9)
    assert payload["log_sentence_probability"] == pytest.approx(
        math.log(0.6) + n * math.log(0.4), rel=1e-9
    )
    assert payload["next"] == pytest.approx({"a": 0.4, "b": 0.0, "<end>": 0.6})
    assert main(args[:-3] + ["--sentence", "a", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["log_prefix_probability"] is None and payload["next"] is None


def _chain_grammar(rules: int) -> str:
    # a right-nested chain: N0 -> 'a' N1 | 'b', N1 -> 'a' N2 | 'b', ... (deep, so recursion fails)
    lines = [f"N{i} -> 'a' N{i + 1} [0.5] | 'b' [0.5]" for i in range(rules // 2 - 1)]
    lines.append(f"N{rules // 2 - 1} -> 'a' [0.5] | 'b' [0.5]")
    return "\n".join(lines) + "\n"


def test_render_refuses_a_grammar_too_large_to_draw(tmp_path, capsys):
    # issue 15 item 2: a 5,000-rule grammar raised RecursionError
    from howwhy.studies.bottle.grammar_figure import MAX_DRAWN_RULES
    from howwhy.studies.cli.main import main

    big = tmp_path / "big.pcfg"
    big.write_text(_chain_grammar(5000))
    out = tmp_path / "big.png"
    assert main(["grammar", "render", "--grammar", str(big), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "5000 rules" in err[0] and f"{MAX_DRAWN_RULES}" in err[0]
    assert not out.exists()
    # a deep grammar under the limit still draws
    small = tmp_path / "small.pcfg"
    small.write_text(_chain_grammar(60))
    assert main(["grammar", "render", "--grammar", str(small), "--out", str(out)]) == 0
    assert out.exists()

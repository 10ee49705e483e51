"""inference.earley: Earley-Stolcke prefix probabilities and the symbolic planner (eq. 2.5-2.6)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_grammar_helpers import FIGURE_2_8, finite_grammars, language

from howwhy.inference.earley import EarleyParser, UngrammaticalPrefixError
from howwhy.inference.planners import SymbolicPlanner
from howwhy.models.grammar import END, Grammar, load_bottle_grammar
from howwhy.sims.bottle.openbottle import load_sentences


def test_figure_2_7_best_sentence_has_probability_0_6():
    g = Grammar.from_string(FIGURE_2_8)
    parser = EarleyParser(g)
    sentences = language(g)
    best = max(sentences, key=sentences.get)
    assert best == ("grasp", "push", "twist", "pull")
    assert parser.sentence_probability(best) == pytest.approx(0.6)
    # the grammar prefix tree of figure 2.7B
    assert parser.prefix_probability(["grasp"]) == pytest.approx(1.0)
    assert parser.prefix_probability(["grasp", "push"]) == pytest.approx(0.6)
    assert parser.prefix_probability(["grasp", "pinch", "twist"]) == pytest.approx(0.4)
    assert parser.next_symbol_distribution(["grasp"]) == pytest.approx(
        {"grasp": 0, "push": 0.6, "twist": 0, "pull": 0, "pinch": 0.4, END: 0}
    )
    law = parser.next_symbol_distribution("grasp push twist pull".split())
    assert law[END] == pytest.approx(1.0)


@settings(max_examples=40, deadline=None)
@given(finite_grammars(), st.data())
def test_prefix_probabilities_match_brute_force(grammar, data):
    parser = EarleyParser(grammar)
    sentences = language(grammar)
    prefixes = {s[:i] for s in sentences for i in range(len(s) + 1)}
    for prefix in prefixes:
        brute = sum(p for s, p in sentences.items() if s[: len(prefix)] == prefix)
        assert parser.prefix_probability(prefix) == pytest.approx(brute, rel=1e-9, abs=1e-15)
        assert parser.sentence_probability(prefix) == pytest.approx(
            sentences.get(prefix, 0.0), rel=1e-9, abs=1e-15
        )
        law = parser.next_symbol_distribution(prefix)
        assert sum(law.values()) == pytest.approx(1.0)
        assert set(law) == set(grammar.terminals) | {END}
        for symbol, p in law.items():
            if symbol != END:
                extended = sum(
                    q for s, q in sentences.items() if s[: len(prefix) + 1] == prefix + (symbol,)
                )
                assert p * parser.prefix_probability(prefix) == pytest.approx(extended, abs=1e-12)
    other = data.draw(st.lists(st.sampled_from(grammar.terminals), max_size=5))
    if tuple(other) not in prefixes:
        assert parser.prefix_probability(other) == 0.0


def test_left_recursion_and_unit_cycles():
    # sentences (b | c) a^n; S -> B -> S is a unit cycle, S -> S 'a' left recursion
    g = Grammar.from_string("S -> S 'a' [0.3] | B [0.5] | 'b' [0.2]\nB -> S [0.4] | 'c' [0.6]")
    parser = EarleyParser(g)
    # the leftmost terminal is b with weight 0.2 against c with 0.5 * 0.6
    assert parser.prefix_probability(["b"]) == pytest.approx(0.4)
    assert parser.prefix_probability(["c"]) == pytest.approx(0.6)

    def closed_form(sentence):
        # p(S => b) = 0.2 / 0.8 through the cycle, p(S => c) = 0.5 * 0.6 / 0.8, and each 'a'
        # multiplies by 0.3 / 0.8 (S -> S 'a', then the cycle again)
        return {"b": 0.25, "c": 0.375}[sentence[0]] * 0.375 ** (len(sentence) - 1)

    for sentence in (("b",), ("c",), ("b", "a"), ("c", "a", "a", "a")):
        assert parser.sentence_probability(sentence) == pytest.approx(closed_form(sentence))
        total = sum(closed_form(sentence + ("a",) * n) for n in range(60))
        assert parser.prefix_probability(sentence) == pytest.approx(total, rel=1e-9)
        assert sum(parser.next_symbol_distribution(sentence).values()) == pytest.approx(1.0)


def test_right_recursion_and_ambiguity():
    g = Grammar.from_string("S -> S S [0.2] | 'a' [0.5] | 'b' [0.3]")
    parser = EarleyParser(g)
    for sentence in (("a",), ("a", "b"), ("a", "b", "a"), ("b", "b", "a", "a")):
        # every binary bracketing is a derivation: Catalan(n - 1) of them, each with n - 1
        # uses of S -> S S
        n = len(sentence)
        leaves = math.prod(0.5 if x == "a" else 0.3 for x in sentence)
        expected = math.comb(2 * (n - 1), n - 1) // n * 0.2 ** (n - 1) * leaves
        assert parser.sentence_probability(sentence) == pytest.approx(expected, rel=1e-9)
    for prefix in ((), ("a",), ("b", "a")):
        assert sum(parser.next_symbol_distribution(prefix).values()) == pytest.approx(1.0)


def test_bad_prefixes_are_named():
    parser = EarleyParser(Grammar.from_string(FIGURE_2_8))
    with pytest.raises(ValueError, match="'grsp' at position 1 is not a terminal"):
        parser.prefix_probability(["grasp", "grsp"])
    assert parser.prefix_probability(["push"]) == 0.0
    with pytest.raises(UngrammaticalPrefixError, match="'push' has probability 0"):
        parser.next_symbol_distribution(["push"])


def test_bottle_corpus_prefixes():
    parser = EarleyParser(load_bottle_grammar())
    for sentence in load_sentences():
        assert parser.sentence_probability(sentence) > 0
        for i in range(len(sentence)):
            law = parser.next_symbol_distribution(sentence[:i])
            assert law[sentence[i]] > 0
            assert sum(law.values()) == pytest.approx(1.0)


def test_symbolic_planner_argmax_and_sampling():
    g = Grammar.from_string(FIGURE_2_8)
    planner = SymbolicPlanner(g)
    assert planner.next_action(["grasp"]) == "push"  # eq. 2.5
    draws = [planner.sample(["grasp"], np.random.default_rng(seed)) for seed in range(200)]
    assert set(draws) == {"push", "pinch"}  # eq. 2.6
    assert 0.5 < draws.count("push") / len(draws) < 0.7
    again = [planner.sample(["grasp"], np.random.default_rng(seed)) for seed in range(200)]
    assert draws == again


def test_figure_2_7_prefix_tree():
    tree = SymbolicPlanner(Grammar.from_string(FIGURE_2_8)).prefix_tree()
    node = tree.find(("grasp", "push", "twist", "pull"))
    assert node.probability == pytest.approx(0.6)
    ends = [c for c in node.children if c.symbol == END]
    assert len(ends) == 1 and ends[0].probability == pytest.approx(0.6)
    assert tree.find(("grasp", "pinch")).probability == pytest.approx(0.4)
    assert tree.to_dict()["root"]["children"][0]["symbol"] == "grasp"
    walked = SymbolicPlanner(Grammar.from_string(FIGURE_2_8)).prefix_tree(["grasp"], depth=1)
    assert walked.find(("grasp",)).kind == "executed"
    assert {c.symbol for c in walked.find(("grasp",)).children} == {"push", "pinch"}


def test_long_sentences_do_not_underflow_or_recurse():
    # issue 15 item 1: prefix b a^n has probability 0.4^n, the sentence 0.6 * 0.4^n
    parser = EarleyParser(Grammar.from_string("S -> S 'a' [0.4] | 'b' [0.6]"))
    for n in (990, 1000, 9999):
        words = ["b"] + ["a"] * n
        assert parser.log_prefix_probability(words) == pytest.approx(n * np.log(0.4), rel=1e-9)
        assert parser.log_sentence_probability(words) == pytest.approx(
            np.log(0.6) + n * np.log(0.4), rel=1e-9
        )
        assert parser.next_symbol_distribution(words) == pytest.approx(
            {"a": 0.4, "b": 0.0, END: 0.6}
        )
    assert parser.prefix_probability(["b"] + ["a"] * 9999) == 0.0  # the linear value underflows
    assert parser.log_prefix_probability(["a"]) == -np.inf
    assert parser.log_sentence_probability([]) == -np.inf
    # short prefixes keep their exact linear values
    assert parser.prefix_probability(["b", "a", "a"]) == pytest.approx(0.16, rel=1e-12)
    assert parser.log_prefix_probability(["b", "a", "a"]) == pytest.approx(np.log(0.16))


def test_a_step_stores_only_the_states_it_touches_whatever_the_grammar_size():
    # issue 15 item 3: predicted states are made when scanned or completed, so a chart set of
    # a 3,001-rule grammar holds a handful of states (the parser before stored all 3,001 at
    # the start); the laws and probabilities are unchanged
    n = 1_000
    rules = [f"S -> N{i} [{1 / n!r}]" for i in range(n)]
    rules += [f"N{i} -> 'w{i}' M{i} [1.0]" for i in range(n)]
    rules += [f"M{i} -> 'end' [1.0]" for i in range(n)]
    grammar = Grammar.from_string("\n".join(rules), renormalize=True)
    parser = EarleyParser(grammar)
    law = parser.next_symbol_distribution([])
    assert law["w7"] == pytest.approx(1 / n) and law["end"] == 0 and law[END] == 0
    assert parser.next_symbol_distribution(["w7"]) == pytest.approx(
        {t: float(t == "end") for t in grammar.terminals} | {END: 0.0}
    )
    assert parser.sentence_probability(["w7", "end"]) == pytest.approx(1 / n)
    assert parser.prefix_probability(["w7", "end", "end"]) == 0
    codes = parser.encode(["w7", "end"])
    assert len(parser._chart(()).alpha) == 1  # the start state only
    assert len(parser._chart(codes[:1]).alpha) <= 3
    assert len(parser._chart(codes).alpha) <= 5


def test_the_cached_law_is_not_changed_by_its_callers():
    parser = EarleyParser(Grammar.from_string(FIGURE_2_8))
    first = parser.next_distribution_codes(parser.encode(["grasp"]))
    first[:] = 0.0
    assert parser.next_symbol_distribution(["grasp"])["push"] == pytest.approx(0.6)

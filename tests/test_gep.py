"""inference.gep: the generalized Earley parser (figure 2.8) and online planning (eq. 2.7)."""

import itertools
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_grammar_helpers import FIGURE_2_8, finite_grammars, language

from howwhy.inference.earley import EarleyParser
from howwhy.inference.gep import (
    GeneralizedEarleyParser,
    ProbabilityMatrixError,
    log_linear_scan,
    log_max_scan,
)
from howwhy.inference.gep_online import OnlinePlanner
from howwhy.inference.planners import look_ahead_tree
from howwhy.inference.prefix_tree import format_probability
from howwhy.models.grammar import END, Grammar, load_bottle_grammar
from howwhy.studies.cli.main import main
from howwhy.studies.run import atomic

LABELS = ("grasp", "push", "pinch", "twist", "pull")


def figure_matrix():
    y = np.full((6, 5), 0.1)
    y[0:2, 0] = y[2:4, 2] = y[4:6, 3] = 0.6
    return y


# Figure 2.8B, as printed (3 decimals, or 1 digit of scientific notation below 1e-3).
FIGURE_TABLE = {
    "grasp": ["0.600", "0.360", "0.036", "0.004", "3.6e-04", "3.6e-05"],
    "grasp push": ["0.000", "0.036", "0.025", "0.005", "6.8e-04", "9.0e-05"],
    "grasp pinch": ["0.000", "0.024", "0.101", "0.069", "0.007", "7.2e-04"],
    "grasp push twist": ["0.000", "0.000", "0.004", "0.003", "0.005", "0.003"],
    "grasp pinch twist": ["0.000", "0.000", "0.002", "0.010", "0.048", "0.033"],
    "grasp push twist pull": ["0.000", "0.000", "0.000", "3.6e-04", "3.2e-04", "4.9e-04"],
    "grasp pinch twist pull": ["0.000", "0.000", "0.000", "2.4e-04", "0.001", "0.005"],
}
FIGURE_PREFIX = {
    "": "1.000",
    "grasp": "0.600",
    "grasp push": "0.060",
    "grasp pinch": "0.119",
    "grasp push twist": "0.009",
    "grasp pinch twist": "0.058",
    "grasp push twist pull": "0.001",
    "grasp pinch twist pull": "0.006",
}


def printed(p: float) -> str:
    return "0.000" if p == 0 else (f"{p:.3f}" if p >= 1e-3 else f"{p:.1e}")


def test_figure_2_8_cached_table_and_prefix_row():
    gep = GeneralizedEarleyParser(Grammar.from_string(FIGURE_2_8))
    result = gep.parse(figure_matrix(), LABELS, exhaustive=True)
    assert set(result.parsing_probability) == set(FIGURE_TABLE) | {""}
    assert result.parsing_probability[""] == [0.0] * 6  # the epsilon column
    for prefix, row in FIGURE_TABLE.items():
        assert [printed(p) for p in result.parsing_probability[prefix]] == row, prefix
    for prefix, value in FIGURE_PREFIX.items():
        assert printed(result.prefix_probability[prefix]) == value, prefix
    assert result.parsing_probability["grasp pinch"][2] == pytest.approx(0.1008)
    assert result.best == ("grasp", "pinch", "twist")
    assert result.probability == pytest.approx(0.032832)
    assert result.segmentation == [["grasp", 0, 2], ["pinch", 2, 4], ["twist", 4, 6]]


def test_best_first_search_stops_early_with_the_same_answer():
    gep = GeneralizedEarleyParser(Grammar.from_string(FIGURE_2_8))
    result = gep.parse(figure_matrix(), LABELS)
    assert result.best == ("grasp", "pinch", "twist")
    # "grasp push twist" (prefix 0.009 < 0.033) is bounded, so its child is never evaluated
    assert "grasp push twist pull" not in result.prefix_probability
    full = gep.parse(figure_matrix(), LABELS, exhaustive=True)
    for prefix, row in result.parsing_probability.items():
        assert row == pytest.approx(full.parsing_probability[prefix])
    complete = gep.parse(figure_matrix(), LABELS, complete=True)
    assert complete.best == ("grasp", "pinch", "twist", "pull")
    whole = full.parsing_probability["grasp pinch twist pull"][-1]
    assert complete.probability == pytest.approx(whole)


def test_json_and_prefix_tree():
    result = GeneralizedEarleyParser(Grammar.from_string(FIGURE_2_8)).parse(figure_matrix(), LABELS)
    payload = json.loads(json.dumps(result.to_json()))
    assert set(payload) == {
        "best",
        "probability",
        "prefix_probability",
        "parsing_probability",
        "segmentation",
        "renormalized_rows",
        "log_probability",
        "log_prefix_probability",
    }
    tree = result.prefix_tree()
    node = tree.find(("grasp", "pinch", "twist"))
    assert format_probability(node.probability) == "0.058"
    ends = [c for c in node.children if c.symbol == END]
    assert format_probability(ends[0].probability) == "0.033"


def brute_force(grammar, y, labels):
    """P(l, T-1) for every grammatical l by enumerating all segmentations."""
    parser = EarleyParser(grammar)
    column = {name: j for j, name in enumerate(labels)}
    frames = len(y)
    sentences = language(grammar)
    prefixes = {s[:i] for s in sentences for i in range(1, len(s) + 1)}
    out = {}
    for prefix in prefixes:
        if len(prefix) > frames:
            continue
        grammar_factor = 1.0
        for i, symbol in enumerate(prefix):
            grammar_factor *= parser.next_symbol_distribution(prefix[:i])[symbol]
        total = 0.0
        for cuts in itertools.combinations(range(1, frames), len(prefix) - 1):
            bounds = (0,) + cuts + (frames,)
            p = grammar_factor
            for symbol, a, b in zip(prefix, bounds, bounds[1:], strict=False):
                for t in range(a, b):
                    p *= y[t, column[symbol]] if symbol in column else 0.0
            total += p
        out[prefix] = total
    return out


@settings(max_examples=30, deadline=None)
@given(finite_grammars(terminals=("a", "b", "c")), st.integers(1, 5), st.data())
def test_best_parse_equals_brute_force(grammar, frames, data):
    sentences = language(grammar)
    # The prefix bound, and so the early stop, holds when no label repeats back to back;
    # otherwise only the exhaustive search is exact.
    repeats = any(x == y for s in sentences for x, y in zip(s, s[1:], strict=False))
    labels = grammar.terminals
    raw = data.draw(
        st.lists(
            st.lists(st.integers(0, 9), min_size=len(labels), max_size=len(labels)),
            min_size=frames,
            max_size=frames,
        )
    )
    y = np.array(raw, dtype=float)
    y[y.sum(axis=1) == 0] = 1.0
    y /= y.sum(axis=1, keepdims=True)
    truth = brute_force(grammar, y, labels)
    result = GeneralizedEarleyParser(grammar).parse(y, labels, exhaustive=repeats)
    best_truth = max(truth.values(), default=0.0)
    assert result.probability == pytest.approx(best_truth, rel=1e-9, abs=1e-300)
    if best_truth > 0:
        assert truth[result.best] == pytest.approx(best_truth, rel=1e-9)
        # the Viterbi segmentation covers the frames with the best sentence's labels
        assert [s[0] for s in result.segmentation] == list(result.best)
        assert result.segmentation[0][1] == 0 and result.segmentation[-1][2] == frames
    for prefix, row in result.parsing_probability.items():
        if prefix:
            expected = truth.get(tuple(prefix.split()), 0.0)
            assert row[-1] == pytest.approx(expected, rel=1e-9, abs=1e-300)


def test_scans_match_loops_with_and_without_zeros():
    rng = np.random.default_rng(0)
    for zero in (None, 7, 0):
        log_a, log_b = np.log(rng.random(40)), np.log(rng.random(40))
        log_b[5] = -np.inf
        if zero is not None:
            log_a[zero] = -np.inf
        h, running, starts, start = -np.inf, -np.inf, [], 0
        expected, expected_max = [], []
        for t, (a, b) in enumerate(zip(log_a, log_b, strict=True)):
            h = np.logaddexp(a + h, b)
            expected.append(h)
            if a + running >= b:
                running = a + running
            else:
                running, start = b, t
            expected_max.append(running)
            starts.append(start)
        assert log_linear_scan(log_a, log_b) == pytest.approx(expected)
        values, found = log_max_scan(log_a, log_b)
        assert values == pytest.approx(expected_max)
        finite = np.isfinite(values)
        assert (found[finite] == np.array(starts)[finite]).all()


def test_zero_probabilities_and_long_inputs():
    grammar = load_bottle_grammar()
    gep = GeneralizedEarleyParser(grammar)
    sentence = "approach grasp pinch twist unpinch ungrasp move grasp twist pull".split()
    y = np.zeros((3 * len(sentence), len(grammar.terminals)))
    for i, symbol in enumerate(sentence):
        y[3 * i : 3 * i + 3, grammar.terminals.index(symbol)] = 1.0
    result = gep.parse(y, complete=True)
    assert result.best == tuple(sentence)
    assert result.probability == pytest.approx(EarleyParser(grammar).sentence_probability(sentence))
    assert result.segmentation[1] == ["grasp", 3, 6]
    rng = np.random.default_rng(1)
    y = rng.dirichlet(np.ones(len(grammar.terminals)), size=5000)
    result = gep.parse(y)
    assert math.isfinite(result.log_probability) and result.probability == 0.0
    assert sum(end - start for _, start, end in result.segmentation) == 5000


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda y: y.__setitem__((2, 1), -0.1), "row 2 has a negative or non-finite value"),
        (lambda y: y.__setitem__((3, 0), np.nan), "row 3 has a negative or non-finite value"),
        (lambda y: y.__setitem__((4, 4), 0.2), "row 4 sums to 1.1"),
    ],
)
def test_bad_rows_are_named(change, message):
    y = figure_matrix()
    change(y)
    gep = GeneralizedEarleyParser(Grammar.from_string(FIGURE_2_8))
    with pytest.raises(ProbabilityMatrixError, match=message):
        gep.parse(y, LABELS)


def test_bad_columns_are_named():
    gep = GeneralizedEarleyParser(Grammar.from_string(FIGURE_2_8))
    with pytest.raises(ProbabilityMatrixError, match="column 4 'pul' is not a terminal"):
        gep.parse(figure_matrix(), LABELS[:4] + ("pul",))
    with pytest.raises(ProbabilityMatrixError, match="5 columns but 4 labels"):
        gep.parse(figure_matrix(), LABELS[:4])
    with pytest.raises(ProbabilityMatrixError, match="'grasp' appears twice"):
        gep.parse(figure_matrix(), ("grasp",) + LABELS[:4])
    with pytest.raises(ProbabilityMatrixError, match="non-empty T x K"):
        gep.parse(np.zeros((0, 5)), LABELS)


def test_online_planner_is_eq_2_7():
    grammar = load_bottle_grammar()
    planner = OnlinePlanner(grammar)
    parser = EarleyParser(grammar)
    rng = np.random.default_rng(3)
    executed = []
    while True:
        q = dict(
            zip(grammar.terminals, rng.dirichlet(np.ones(len(grammar.terminals))), strict=True)
        )
        law = planner.next_action_distribution(q)
        assert sum(law.values()) == pytest.approx(1.0)
        g = parser.next_symbol_distribution(executed)
        weights = {k: g[k] * q[k] for k in grammar.terminals}
        total = sum(weights.values())
        if total == 0:
            assert law == {**{k: 0.0 for k in grammar.terminals}, END: 1.0}
            break
        for k in grammar.terminals:
            assert law[k] == pytest.approx(weights[k] / total)
        action = planner.next_action(q)
        assert action == max(weights, key=weights.get)
        planner.observe(action)
        executed.append(action)
    assert parser.sentence_probability(executed) > 0
    matrix = planner.matrix  # executed rows one-hot, then the last (pending) haptic row
    assert matrix.shape == (len(executed) + 1, len(grammar.terminals))
    assert set(np.unique(matrix[:-1])) == {0.0, 1.0}
    assert [grammar.terminals[i] for i in matrix[:-1].argmax(axis=1)] == executed
    assert matrix[-1] == pytest.approx(list(q.values()))


def test_online_planner_errors_and_tree():
    planner = OnlinePlanner(Grammar.from_string(FIGURE_2_8))
    with pytest.raises(ValueError, match="'open' is not a terminal"):
        planner.next_action_distribution({"open": 1.0})
    with pytest.raises(ValueError, match=r"haptic_probs\['grasp'\] = -1.0"):
        planner.next_action_distribution({"grasp": -1.0})
    with pytest.raises(ValueError, match="step 0: action 'push' is ungrammatical"):
        planner.observe("push")
    planner.observe("grasp")
    law = planner.next_action_distribution({"push": 0.2, "pinch": 0.6, "twist": 0.2})
    assert law["pinch"] == pytest.approx(0.4 * 0.6 / (0.4 * 0.6 + 0.6 * 0.2))
    tree = look_ahead_tree(planner.parser, planner.executed, law, 2, "GEP")
    current = tree.find(("grasp",))
    assert current.kind == "executed"
    candidates = {c.symbol: c for c in current.children}
    assert candidates["pinch"].probability == pytest.approx(law["pinch"])
    assert [c.symbol for c in candidates["pinch"].children] == ["twist"]
    assert planner.matrix.shape == (2, 5)  # one executed row and the pending haptic row
    with pytest.raises(ValueError, match="every grammatical next action has haptic probability 0"):
        planner.next_action_distribution({"grasp": 1.0})
    planner.reset()
    assert planner.executed == () and planner.matrix.shape == (0, 5)


def test_online_planner_falls_back_to_the_grammar_below_the_haptic_floor():
    planner = OnlinePlanner(Grammar.from_string(FIGURE_2_8), haptic_floor=1e-12)
    planner.observe("grasp")  # g(push) = 0.6, g(pinch) = 0.4
    log_law = planner.next_action_log_distribution({"push": -200.0, "pinch": -300.0})
    assert log_law["push"] == pytest.approx(math.log(0.6)) and planner.note.startswith(
        "step 1: every grammatical next action has haptic probability below 1e-12"
    )
    log_law = planner.next_action_log_distribution({"push": -200.0, "pinch": -20.0})
    assert planner.note is None and log_law["pinch"] > log_law["push"]
    with pytest.raises(ValueError, match="haptic_floor must be in"):
        OnlinePlanner(Grammar.from_string(FIGURE_2_8), haptic_floor=1.0)


def test_cli_parse(tmp_path, capsys):
    grammar = tmp_path / "g.pcfg"
    grammar.write_text(FIGURE_2_8)
    probs = tmp_path / "p.csv"
    rows = [",".join(LABELS)] + [",".join(str(v) for v in row) for row in figure_matrix()]
    probs.write_text("\n".join(rows) + "\n")
    tree = tmp_path / "tree.png"
    assert (
        main(
            [
                "gep",
                "parse",
                "--grammar",
                str(grammar),
                "--probs",
                str(probs),
                "--json",
                "--frames",
                "--tree-png",
                str(tree),
            ]
        )
        == 0
    )
    payload = json.loads(capsys.readouterr().out)
    assert payload["best"] == ["grasp", "pinch", "twist"]
    assert payload["probability"] == pytest.approx(0.032832)
    assert payload["parsing_probability"]["grasp pinch"][2] == pytest.approx(0.1008)
    assert payload["segmentation"][0] == ["grasp", 0, 2]
    assert tree.stat().st_size > 0
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(rows[:3] + ["0.5,0.5,0.5,0,0"]) + "\n")
    assert main(["gep", "parse", "--grammar", str(grammar), "--probs", str(bad)]) == 2
    assert "row 2 sums to 1.5" in capsys.readouterr().err
    # without --frames the JSON leaves out the per-frame table, and only it
    assert main(["gep", "parse", "--grammar", str(grammar), "--probs", str(probs), "--json"]) == 0
    short = json.loads(capsys.readouterr().out)
    assert set(payload) - set(short) == {"parsing_probability"}
    assert short["log_prefix_probability"] == payload["log_prefix_probability"]
    assert main(["gep", "parse", "--grammar", str(grammar), "--probs", str(probs), "--frames"]) == 2
    assert "--frames: the per-frame table is part of the JSON output" in capsys.readouterr().err
    bad.write_text("grasp,open\n0.5,0.5\n")
    assert main(["gep", "parse", "--grammar", str(grammar), "--probs", str(bad)]) == 2
    assert "'open' is not a terminal" in capsys.readouterr().err
    bad.write_text("grasp,push\n0.5,x\n")
    assert main(["gep", "parse", "--grammar", str(grammar), "--probs", str(bad)]) == 2
    assert "bad.csv:2: non-numeric" in capsys.readouterr().err


def test_prefix_tree_renders(tmp_path):
    result = GeneralizedEarleyParser(Grammar.from_string(FIGURE_2_8)).parse(figure_matrix(), LABELS)
    import matplotlib.pyplot as plt

    fig = result.prefix_tree().figure(highlight=result.best)
    path = atomic.write_figure(tmp_path / "tree.png", fig)
    plt.close(fig)
    assert path.read_bytes()[:4] == b"\x89PNG"
    assert json.loads(json.dumps(result.prefix_tree().to_dict()))["root"]["symbol"] == "ε"


def test_max_prefixes_stops_a_recursive_search():
    grammar = Grammar.from_string("S -> 'a' S [0.5] | 'b' [0.5]")
    y = np.tile([0.5, 0.5], (20, 1))
    gep = GeneralizedEarleyParser(grammar)
    assert gep.parse(y, exhaustive=True).exhausted
    stopped = gep.parse(y, exhaustive=True, max_prefixes=5)
    assert not stopped.exhausted and len(stopped.prefix_probability) == 5
    with pytest.raises(ValueError, match="max_prefixes must be at least 1"):
        gep.parse(y, max_prefixes=0)


# ----- issue 14: rounded rows, missing terminals, file lines, options -----------------------------
def test_rows_within_the_tolerance_are_renormalised_and_reported():
    gep = GeneralizedEarleyParser(Grammar.from_string(FIGURE_2_8))
    exact = gep.parse(figure_matrix(), LABELS)
    assert exact.renormalized_rows == ()
    rounded = figure_matrix()
    rounded[1] = [0.6, 0.1, 0.1, 0.1, 0.0999]  # a softmax printed to 4 decimals: 0.9999
    rounded[3, 2] = 0.6009
    result = gep.parse(rounded, LABELS)
    assert result.renormalized_rows == (1, 3)
    fixed = rounded.copy()
    fixed[[1, 3]] /= fixed[[1, 3]].sum(axis=1, keepdims=True)
    assert result.probability == pytest.approx(gep.parse(fixed, LABELS).probability, rel=1e-12)
    assert result.to_json()["renormalized_rows"] == [1, 3]
    off = figure_matrix()
    off[2, 0] = 0.102  # 1.002: beyond the tolerance
    with pytest.raises(ProbabilityMatrixError, match=r"row 2 sums to 1.002, not 1 \(tolerance"):
        gep.parse(off, LABELS)
    assert gep.parse(off, LABELS, renormalize=True).renormalized_rows == (2,)
    off[2] = 0.0
    with pytest.raises(ProbabilityMatrixError, match="row 2 sums to 0"):
        gep.parse(off, LABELS, renormalize=True)
    with pytest.raises(ProbabilityMatrixError, match="row 1 sums to 0.9999, not 1"):
        gep.parse(rounded, LABELS, tolerance=1e-6)


def test_a_header_missing_terminals_is_an_error_unless_missing_zero():
    gep = GeneralizedEarleyParser(Grammar.from_string(FIGURE_2_8))
    y = figure_matrix()
    keep = [0, 1, 3]  # grasp, push, twist: no pinch, no pull
    rows = y[:, keep] / y[:, keep].sum(axis=1, keepdims=True)
    labels = [LABELS[i] for i in keep]
    with pytest.raises(ProbabilityMatrixError, match="no column for the terminals 'pull', 'pinch'"):
        gep.parse(rows, labels)
    zero = gep.parse(rows, labels, missing="zero", exhaustive=True)
    padded = np.zeros((6, 5))
    padded[:, keep] = rows
    assert zero.prefix_probability == gep.parse(padded, LABELS, exhaustive=True).prefix_probability
    with pytest.raises(ValueError, match="missing must be 'error' or 'zero'"):
        gep.parse(rows, labels, missing="drop")


def test_a_terminal_with_a_space_cannot_collide_with_a_prefix_key():
    from howwhy.models.grammar import GrammarError

    with pytest.raises(GrammarError, match="terminal 'a b' contains whitespace"):
        Grammar.from_string("S -> 'a' 'b' [0.5] | 'a b' [0.5]")


def _cli_files(tmp_path, rows):
    grammar = tmp_path / "g.pcfg"
    grammar.write_text(FIGURE_2_8)
    probs = tmp_path / "p.csv"
    probs.write_text("\n".join(rows) + "\n")
    return ["gep", "parse", "--grammar", str(grammar), "--probs", str(probs)]


def test_cli_names_the_file_line_and_missing_terminals(tmp_path, capsys):
    matrix = [",".join(str(v) for v in row) for row in figure_matrix()]
    header = ",".join(LABELS)
    # blank lines: the message names the file's line (7), not a row count
    command = _cli_files(tmp_path, [header, "", matrix[0], "", matrix[1], "", "0.5,0.5,0.5,0,0"])
    assert main(command) == 2
    err = capsys.readouterr().err
    assert "p.csv:7: row 2 sums to 1.5" in err and "file line 2" not in err
    # a header that leaves out grammar terminals: an error naming them, or --missing zero
    command = _cli_files(tmp_path, ["grasp,push,twist", "0.6,0.2,0.2", "0.2,0.6,0.2"])
    assert main(command) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "p.csv: no column for the terminals 'pull', 'pinch'" in err and "--missing zero" in err
    assert main(command + ["--missing", "zero", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["best"] == ["grasp", "push"]


def test_cli_renormalises_rounded_input_and_says_so_once(tmp_path, capsys):
    rounded = (
        [header := ",".join(LABELS)] + ["0.6,0.1,0.1,0.1,0.0999"] * 3 + ["0.1,0.1,0.6,0.1,0.1"]
    )
    command = _cli_files(tmp_path, rounded)
    assert main(command + ["--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["renormalized_rows"] == [0, 1, 2]
    assert err.count("renormalised") == 1
    assert "renormalised 3 rows of" in err and "within 0.001 of 1 (lines 2-4)" in err
    (tmp_path / "g.pcfg").write_text(FIGURE_2_8.replace("[0.4]", "[0.39999]"))
    assert main(command) == 0
    err = capsys.readouterr().err
    assert "renormalised 1 nonterminal of" in err and "X (sum 0.99999)" in err
    off = [header, "0.6,0.1,0.1,0.1,0.2"]
    command = _cli_files(tmp_path, off)
    assert main(command) == 2
    err = capsys.readouterr().err
    assert "p.csv:2: row 0 sums to 1.1, not 1 (tolerance 0.001; --renormalize" in err
    assert main(command + ["--renormalize"]) == 0
    assert "renormalised 1 row of" in capsys.readouterr().err
    (tmp_path / "g.pcfg").write_text(FIGURE_2_8.replace("[0.4]", "[0.3]"))
    assert main(command) == 2
    assert "sum to 0.9, not 1 (tolerance 0.01; --renormalize rescales" in capsys.readouterr().err
    assert main(command + ["--renormalize"]) == 0


def test_cli_options_are_checked_at_parse_time(tmp_path, capsys):
    rows = [",".join(LABELS)] + [",".join(str(v) for v in row) for row in figure_matrix()]
    command = _cli_files(tmp_path, rows)
    for value in ("0", "-3", "x", str(10**9)):
        with pytest.raises(SystemExit) as stop:
            main(command + ["--max-prefixes", value])
        assert stop.value.code == 2
        assert "argument --max-prefixes" in capsys.readouterr().err
    # --tree-png into a missing folder creates it; a path under a file is a clear error
    assert main(command + ["--tree-png", str(tmp_path / "new" / "dir" / "t.png")]) == 0
    assert (tmp_path / "new" / "dir" / "t.png").read_bytes()[:4] == b"\x89PNG"
    capsys.readouterr()
    assert main(command + ["--tree-png", str(tmp_path / "p.csv" / "t.png")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("howwhy gep: error: --tree-png ")


def test_cli_json_gives_log_probabilities_of_long_matrices(tmp_path, capsys):
    # issue 15 item 3: a long matrix's best parse underflows once taken out of log space
    frames = 20_000
    matrix = np.full((frames, len(LABELS)), 0.1)
    matrix[:, LABELS.index("grasp")] = 0.6
    rows = [",".join(LABELS)] + [",".join(str(v) for v in row) for row in matrix]
    assert main(_cli_files(tmp_path, rows) + ["--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["probability"] == 0.0  # the linear value, kept, underflows
    assert payload["log_probability"] < -1000
    assert set(payload["log_prefix_probability"]) == set(payload["prefix_probability"])
    for key, value in payload["prefix_probability"].items():
        assert value == 0.0 or payload["log_prefix_probability"][key] == pytest.approx(
            np.log(value)
        )
    # short inputs: the log values match the linear ones
    rows = [",".join(LABELS)] + [",".join(str(v) for v in row) for row in figure_matrix()]
    assert main(_cli_files(tmp_path, rows) + ["--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["log_probability"] == pytest.approx(np.log(0.032832))
    for key, value in payload["prefix_probability"].items():
        if value > 0:
            assert payload["log_prefix_probability"][key] == pytest.approx(np.log(value))


def test_gep_parse_says_where_it_wrote_the_tree(tmp_path, capsys):
    # issue 15 item 12
    grammar, probs = tmp_path / "g.pcfg", tmp_path / "p.csv"
    grammar.write_text("S -> 'a' 'b' [1.0]\n")
    probs.write_text("a,b\n0.9,0.1\n0.2,0.8\n")
    tree = tmp_path / "tree.png"
    command = ["gep", "parse", "--grammar", str(grammar), "--probs", str(probs)]
    assert main([*command, "--tree-png", str(tree)]) == 0
    assert f"wrote {tree}" in capsys.readouterr().err.splitlines()
    assert tree.read_bytes()[:4] == b"\x89PNG"


# ----- issue 17 item 7: the compiled kernel gives the numpy reference's results -----------------
def _same_result(a, b):
    assert a.best == b.best and a.segmentation == b.segmentation and a.exhausted == b.exhausted
    assert a.log_probability == pytest.approx(b.log_probability, rel=1e-9, abs=1e-9)
    assert set(a.log_prefix_probability) == set(b.log_prefix_probability)
    for key, value in a.log_prefix_probability.items():
        assert value == pytest.approx(b.log_prefix_probability[key], rel=1e-9, abs=1e-9), key
        np.testing.assert_allclose(
            a.log_parsing_probability[key], b.log_parsing_probability[key], rtol=1e-9, atol=1e-9
        )


@pytest.mark.parametrize("seed", range(6))
def test_compiled_kernel_equals_the_numpy_reference_on_random_inputs(seed):
    rng = np.random.default_rng(seed)
    grammar = load_bottle_grammar() if seed % 2 else Grammar.from_string(FIGURE_2_8)
    compiled = GeneralizedEarleyParser(grammar)
    reference = GeneralizedEarleyParser(grammar, compiled.parser, kernel="numpy")
    terminals = len(grammar.terminals)
    for frames in (1, 2, 9, 400):
        y = rng.dirichlet(np.full(terminals, 0.3), size=frames)
        if seed >= 2:  # exact zeros: the reference's associative-scan branch
            y[rng.random(y.shape) < 0.2] = 0.0
            y[:, rng.integers(terminals)] = 0.0 if seed == 4 else y[:, 0]
            y[y.sum(axis=1) == 0, 0] = 1.0
            y /= y.sum(axis=1, keepdims=True)
        for options in ({}, {"exhaustive": True, "max_prefixes": 300}, {"complete": True}):
            _same_result(compiled.parse(y, **options), reference.parse(y, **options))


def test_compiled_kernel_on_long_one_hot_and_figure_inputs():
    grammar = Grammar.from_string(FIGURE_2_8)
    compiled = GeneralizedEarleyParser(grammar)
    reference = GeneralizedEarleyParser(grammar, kernel="numpy")
    _same_result(
        compiled.parse(figure_matrix(), LABELS, exhaustive=True),
        reference.parse(figure_matrix(), LABELS, exhaustive=True),
    )
    y = np.zeros((30_000, len(LABELS)))
    y[:10_000, 0] = y[10_000:20_000, 2] = y[20_000:, 3] = 1.0  # one-hot: log y = 0 or -inf
    y = 0.9 * y + 0.02
    _same_result(compiled.parse(y, LABELS), reference.parse(y, LABELS))
    assert compiled.parse(y, LABELS).segmentation == [
        ["grasp", 0, 10_000],
        ["pinch", 10_000, 20_000],
        ["twist", 20_000, 30_000],
    ]
    with pytest.raises(ValueError, match="kernel must be one of compiled, numpy, got 'jax'"):
        GeneralizedEarleyParser(grammar, kernel="jax")


def test_parse_reports_its_progress():
    seen = []
    grammar = Grammar.from_string("S -> S 'a' [0.5] | 'a' [0.5]")
    result = GeneralizedEarleyParser(grammar).parse(
        np.ones((50, 1)), ["a"], exhaustive=True, max_prefixes=20, progress=seen.append
    )
    assert not result.exhausted and seen == sorted(seen) and seen[-1] == 20
    assert len(seen) == len(result.log_prefix_probability) - 1


def test_cli_json_gives_frames_per_second_and_progress_when_asked(tmp_path, howwhy, monkeypatch):
    from howwhy.studies.cli import grammar as grammar_cli

    rows = [",".join(LABELS)] + [",".join(str(v) for v in row) for row in figure_matrix()]
    command = _cli_files(tmp_path, rows)
    code, out, err = howwhy(*command, "--json")
    payload = json.loads(out)
    assert code == 0 and err == "" and payload["frames_per_second"] > 0
    assert payload["best"] == ["grasp", "pinch", "twist"]
    code, out, _ = howwhy(*command)
    assert code == 0 and "frames/s)" in out.splitlines()[0]
    monkeypatch.setattr(grammar_cli, "PROGRESS_AFTER_S", 0.0)
    code, _, err = howwhy(*command, "--progress")
    assert code == 0 and "gep parse: prefixes evaluated, 6 frames" in err
    code, _, err = howwhy(*command, "--progress", "--quiet")
    assert code == 0 and err == ""


# ----- issue 17 item 7: the scaled linear kernel, and its log-space fallback -----------------
def _log_space_rows(result) -> int:
    """How many of a compiled parse's rows the exact log-space kernel made (white-box)."""
    return sum(isinstance(row, np.ndarray) for row in result.log_parsing_probability._rows.values())


@pytest.mark.parametrize("sharpness", [1.0, 6.0, 25.0, 150.0])
def test_linear_kernel_equals_the_reference_on_sharp_rows_and_falls_back(sharpness):
    # softmax rows whose labels lie about `sharpness` nats apart: at 150 a block of 32 frames
    # spans far more than float64's ~1,400 nats, so those children go to the log-space kernel
    rng = np.random.default_rng(int(sharpness))
    grammar = load_bottle_grammar()
    compiled = GeneralizedEarleyParser(grammar)
    reference = GeneralizedEarleyParser(grammar, compiled.parser, kernel="numpy")
    logits = sharpness * rng.standard_normal((300, len(grammar.terminals)))
    y = np.exp(logits - logits.max(axis=1, keepdims=True))
    y /= y.sum(axis=1, keepdims=True)
    for options in ({}, {"exhaustive": True, "max_prefixes": 120}):
        result = compiled.parse(y, **options)
        _same_result(result, reference.parse(y, **options))
        if sharpness <= 1.0:
            assert _log_space_rows(result) == 0
        if sharpness >= 150.0:
            assert _log_space_rows(result) > 0


def test_linear_kernel_mixes_linear_and_log_space_rows():
    # grasp has probability exactly 0 from frame 100 on (legitimate zeros, kept linear); in
    # frames 100-139 push, twist and pull are e^-400: "grasp push" then decays past float64's
    # range within a block with no parent term to hold it up, so it (and everything below it)
    # goes to the log-space kernel, while "grasp pinch" stays linear (so does "grasp pinch
    # twist", e^-400 below its parent there; "... pull", e^-800 below, may not)
    grammar = Grammar.from_string(FIGURE_2_8)
    y = np.random.default_rng(5).dirichlet(np.ones(5), size=400)
    y[100:, 0] = 0.0
    y[100:140] = [0.0, math.exp(-400.0), 1.0, math.exp(-400.0), math.exp(-400.0)]
    y /= y.sum(axis=1, keepdims=True)
    compiled = GeneralizedEarleyParser(grammar)
    reference = GeneralizedEarleyParser(grammar, compiled.parser, kernel="numpy")
    result = compiled.parse(y, LABELS, exhaustive=True)
    _same_result(result, reference.parse(y, LABELS, exhaustive=True))
    in_log = {
        k for k, row in result.log_parsing_probability._rows.items() if isinstance(row, np.ndarray)
    }
    assert {"grasp push", "grasp push twist", "grasp push twist pull"} <= in_log
    assert not in_log & {"grasp", "grasp pinch", "grasp pinch twist"}


# ----- brief item 2: OnlinePlanner's eq. 2.7 in log space -------------------------------------
def test_online_planner_keeps_a_sharp_row_above_zero():
    planner = OnlinePlanner(Grammar.from_string(FIGURE_2_8))
    planner.observe("grasp")  # g(push) = 0.6, g(pinch) = 0.4
    log_law = planner.next_action_log_distribution({"pinch": 0.0, "push": -150.0})
    expected = math.log(0.6) - 150.0 - np.logaddexp(math.log(0.4), math.log(0.6) - 150.0)
    assert log_law["push"] == pytest.approx(expected, rel=1e-12)
    assert log_law["pinch"] == pytest.approx(0.0, abs=1e-60)
    assert log_law["twist"] == -math.inf and log_law[END] == -math.inf
    # the linear form of the same row: a 150-nat gap is far from float64's underflow
    law = planner.next_action_distribution({"pinch": 1.0, "push": math.exp(-150.0)})
    assert 0 < law["push"] == pytest.approx(math.exp(expected), rel=1e-9)
    # an 800-nat gap has no linear form at all (e^-800 = 0), but stays finite in log space
    log_law = planner.next_action_log_distribution({"pinch": 0.0, "push": -800.0})
    assert log_law["push"] == pytest.approx(math.log(1.5) - 800.0, rel=1e-12)
    assert planner.next_action({"pinch": 0.1, "push": 0.9}) == "push"
    with pytest.raises(ValueError, match=r"haptic_log_probs\['push'\] = 0.5 is not a log-prob"):
        planner.next_action_log_distribution({"push": 0.5})
    with pytest.raises(ValueError, match="haptic_log_probs: 'open' is not a terminal"):
        planner.next_action_log_distribution({"open": 0.0})


def test_parse_reads_the_callers_matrix_without_changing_it():
    # validate_probabilities no longer copies a float64 matrix; rescaling must still copy
    gep = GeneralizedEarleyParser(Grammar.from_string(FIGURE_2_8))
    rounded = figure_matrix()
    rounded[1] = [0.6, 0.1, 0.1, 0.1, 0.0999]
    before = rounded.copy()
    for kernel in ("compiled", "numpy"):
        parser = GeneralizedEarleyParser(gep.grammar, gep.parser, kernel=kernel)
        assert parser.parse(rounded, LABELS).renormalized_rows == (1,)
        assert parser.parse(rounded.T.copy().T, LABELS).renormalized_rows == (1,)  # F order
        np.testing.assert_array_equal(rounded, before)


def test_a_parser_reuses_its_scratch_without_mixing_parses():
    # the transposed y and the Viterbi rows are kept between parses: a result must not depend
    # on what the parser parsed before, nor change when it parses again
    grammar = load_bottle_grammar()
    kept = GeneralizedEarleyParser(grammar)
    rng = np.random.default_rng(11)
    terminals = list(grammar.terminals)
    inputs = []
    for frames in (300, 120, 300, 300):
        y = rng.dirichlet(np.ones(len(terminals)), size=frames)
        labels = terminals if frames != 120 else terminals[::-1]  # a column order, once
        inputs.append((y, labels))
    first = kept.parse(*inputs[0])
    snapshot = {k: v.copy() for k, v in first.log_parsing_probability.items()}
    segments = [list(s) for s in first.segmentation]
    for y, labels in inputs[1:]:
        fresh = GeneralizedEarleyParser(grammar, kept.parser)
        _same_result(kept.parse(y, labels), fresh.parse(y, labels))
    assert first.segmentation == segments
    for key, row in snapshot.items():
        np.testing.assert_array_equal(first.log_parsing_probability[key], row)
    # a dropped result's row blocks serve the next parse of the same length (white-box)
    y, labels = inputs[0]
    kept.parse(y, labels)  # dropped at once: its blocks become the spare ones
    spare = {id(block) for blocks in kept._spare_rows.values() for block in blocks}
    again = kept.parse(y, labels)
    reused = {
        id(row.mantissa.base)
        for row in again.log_parsing_probability._rows.values()
        if row is not None
    }
    assert spare and reused <= spare
    _same_result(again, GeneralizedEarleyParser(grammar, kept.parser).parse(y, labels))


def test_validation_loads_neither_numba_nor_scipy():
    # a command line refuses a malformed matrix before the parser's compiled kernels load
    code = (
        "import sys; from howwhy.inference.gep_validation import validate_probabilities; "
        "from howwhy.models.grammar import load_bottle_grammar; "
        "g = load_bottle_grammar(); "
        "validate_probabilities([[1.0] + [0.0] * (len(g.terminals) - 1)], None, g); "
        "print(sorted(m for m in ('numba', 'scipy') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_matrix_reader_keeps_the_csv_readings_and_file_lines(tmp_path):
    from howwhy.studies.cli import UsageError
    from howwhy.studies.cli.gep import read_probability_csv

    path = tmp_path / "p.csv"
    # a byte-order mark, CRLF line ends, blank and comma-only lines, spaces, quoted cells
    path.write_bytes(
        b'\xef\xbb\xbf\r\ngrasp, push\r\n0.25,0.75\r\n,\r\n 0.5 , 0.5\r\n\r\n"1.0","0"\r\n'
    )
    labels, matrix, lines = read_probability_csv(path)
    assert labels == ["grasp", "push"] and lines == [3, 5, 7]
    assert matrix.tolist() == [[0.25, 0.75], [0.5, 0.5], [1.0, 0.0]]
    path.write_text("grasp,push\n0.5,0.5\n\n0.5,0.25,0.25\n")
    with pytest.raises(UsageError, match=r"p.csv:4: 3 values, header has 2 columns"):
        read_probability_csv(path)
    path.write_text("grasp,push\n0.5,0.5\n\n0.5,nope\n")
    with pytest.raises(UsageError, match=r"p.csv:4: non-numeric value in \['0.5', 'nope'\]"):
        read_probability_csv(path)
    path.write_text("\n\n")
    with pytest.raises(UsageError, match="empty file"):
        read_probability_csv(path)

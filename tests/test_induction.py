"""howwhy.inference.induction: greedy And-Or fragment pursuit (eq. 2.4) and `howwhy grammar`."""

import json
import math

import pytest

from howwhy.inference.earley import EarleyParser
from howwhy.inference.induction import (
    corpus_log_likelihood,
    induce_grammar,
    leave_one_out,
    sentence_list_grammar,
)
from howwhy.models.grammar import Grammar
from howwhy.sims.bottle.openbottle import DATA_DIR, load_sentences
from howwhy.studies.cli.main import main

TOY = ["go a x b c d"] * 3 + ["go a y b c d"] * 2 + ["stop a x b c d"] * 2 + ["stop a y b c d"]


def split(corpus):
    return [tuple(s.split()) for s in corpus]


def test_sentence_list_grammar_lists_every_sentence():
    g = sentence_list_grammar(split(TOY))
    assert len(g.rules) == 4
    assert EarleyParser(g).sentence_probability(tuple("go a x b c d".split())) == pytest.approx(
        3 / 8
    )
    assert g.size == 4 * 6 + 4


def test_fragments_compress_and_keep_every_sentence():
    corpus = split(TOY)
    result = induce_grammar(corpus, alpha=1.0)
    before, after = result.summary(corpus)["initial"], result.summary(corpus)["induced"]
    assert after["size"] < before["size"]
    assert after["log_posterior"] > before["log_posterior"]
    assert all(EarleyParser(result.grammar).sentence_probability(s) > 0 for s in corpus)
    posteriors = [s.log_posterior for s in result.steps]
    assert posteriors == sorted(posteriors) and all(s.gain > 0 for s in result.steps)
    # the search's own bookkeeping of |G| is the grammar's description length
    assert result.steps[-1].size == result.grammar.size
    assert result.steps[-1].log_likelihood <= after["log_likelihood"] + 1e-9
    # Or-nodes over go | stop and x | y generalise to a sentence never seen
    assert result.grammar.or_nodes
    unseen = split(TOY[:-1])
    assert EarleyParser(induce_grammar(unseen, 1.0).grammar).sentence_probability(corpus[-1]) > 0


def test_alpha_zero_keeps_the_sentence_list():
    corpus = split(TOY)
    result = induce_grammar(corpus, alpha=0.0)
    assert result.grammar == sentence_list_grammar(corpus, source="<induced>")
    assert not result.steps
    with pytest.raises(ValueError, match="alpha must be a non-negative number"):
        induce_grammar(corpus, alpha=-1.0)


def test_larger_alpha_never_gives_a_larger_grammar():
    corpus = load_sentences()
    sizes = [induce_grammar(corpus, alpha).grammar.size for alpha in (0.25, 1.0, 4.0)]
    assert sizes == sorted(sizes, reverse=True)


def test_openbottle_induction():
    corpus = load_sentences()
    result = induce_grammar(corpus, alpha=1.0)
    assert len(corpus) == 65
    assert all(EarleyParser(result.grammar).sentence_probability(s) > 0 for s in corpus)
    assert result.grammar.size < result.initial.size
    Grammar.from_string(result.grammar.to_string())  # writes a valid file


def test_leave_one_out():
    corpus = split(TOY)
    held = leave_one_out(corpus, alpha=1.0)
    assert held["sentences"] == len(corpus) == len(held["per_sentence"])
    # "stop a y b c d" occurs once: without it the sentence list cannot generate it
    baseline = leave_one_out(corpus, alpha=0.0)
    assert baseline["zero_probability"] >= 1
    assert held["zero_probability"] <= baseline["zero_probability"]


def test_cli_induce_prefix_render(tmp_path, capsys):
    out, png = tmp_path / "g.pcfg", tmp_path / "g.png"
    corpus = DATA_DIR / "sentences_labeled.txt"
    assert (
        main(
            [
                "grammar",
                "induce",
                "--corpus",
                str(corpus),
                "--alpha",
                "1",
                "--out",
                str(out),
                "--png",
                str(png),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "before (sentence list)" in text and "|G| = 86" in text and "log posterior" in text
    assert Grammar.from_file(out).size < 86 and png.stat().st_size > 0
    assert (
        main(["grammar", "prefix", "--grammar", str(out), "--sentence", "approach grasp", "--json"])
        == 0
    )
    payload = json.loads(capsys.readouterr().out)
    assert set(payload) == {
        "prefix_probability",
        "sentence_probability",
        "log_prefix_probability",
        "log_sentence_probability",
        "next",
    }
    assert payload["prefix_probability"] == pytest.approx(1.0)
    assert sum(payload["next"].values()) == pytest.approx(1.0)
    assert payload["next"]["push"] > payload["next"]["pinch"] > 0
    assert main(["grammar", "prefix", "--sentence", "pull", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["next"] is None
    assert main(["grammar", "prefix", "--sentence", "grasp opn"]) == 2
    assert "'opn' at position 1" in capsys.readouterr().err
    bad = tmp_path / "bad.pcfg"
    bad.write_text("S -> 'a' [0.5]\n")
    assert main(["grammar", "render", "--grammar", str(bad), "--out", str(png)]) == 2
    assert "bad.pcfg:1" in capsys.readouterr().err
    assert main(["grammar", "induce", "--corpus", str(corpus), "--alpha", "2", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["sentences"] == 65 and summary["initial"]["size"] == 86
    assert summary["induced"]["log_posterior"] > summary["initial"]["log_posterior"]
    assert summary["steps"] and all(step["gain"] > 0 for step in summary["steps"])
    assert main(["grammar", "induce", "--corpus", str(tmp_path / "none.txt")]) == 2
    assert main(["grammar", "render", "--out", str(png)]) == 0


def test_reference_java_grammar_is_sized_with_the_same_measure():
    from howwhy.studies.bottle.grammar_induction import reference_grammar

    grammar, counts = reference_grammar()
    assert counts == {"and_nodes": 17, "or_nodes": 33, "or_nodes_with_branches": 7}
    assert grammar.start == "N59" and len(grammar.terminals) == 10
    assert grammar.node_counts()["and_nodes"] == 17
    assert grammar.size == 92  # 36 And-children + 33 Or-children + 23 single-branch wrappers


@pytest.mark.slow
def test_grammar_induction_study(tmp_path):
    assert (
        main(
            [
                "reproduce",
                "--only",
                "grammar-induction",
                "--out",
                str(tmp_path),
                "--quiet",
                "--workers",
                "1",
            ]
        )
        == 0
    )
    results = json.loads((tmp_path / "grammar-induction" / "results.json").read_text())
    assert results["figure_2_8_cells_matching"] == results["figure_2_8_cells"] == 49
    assert results["corpus_sentences_generated"] == 65
    assert results["induced_size"] < results["sentence_list_size"]
    assert results["nuts_mean_gap"] < 0.02


# ----- issue 14: options checked at parse time, output paths first, rounded grammar files -------
@pytest.mark.parametrize(
    "value, message",
    [
        ("-1", "argument --alpha: -1 is below the minimum 0"),
        ("nan", "argument --alpha: nan is not a finite number"),
        ("inf", "argument --alpha: inf is not a finite number"),
        ("x", "argument --alpha: 'x' is not a number"),
    ],
)
def test_cli_alpha_is_checked_at_parse_time(tmp_path, capsys, value, message):
    corpus = tmp_path / "c.txt"
    corpus.write_text("a b\n")
    with pytest.raises(SystemExit) as stop:
        main(["grammar", "induce", "--corpus", str(corpus), "--alpha", value])
    assert stop.value.code == 2
    assert message in capsys.readouterr().err


def test_cli_output_paths_are_checked_before_the_work(tmp_path, capsys):
    corpus = tmp_path / "c.txt"
    corpus.write_text("a b\na c\n")
    under_a_file = tmp_path / "c.txt" / "g.pcfg"
    assert main(["grammar", "induce", "--corpus", str(corpus), "--out", str(under_a_file)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out " in err and "is a file, not a folder" in err
    assert main(["grammar", "induce", "--corpus", str(corpus), "--png", str(tmp_path)]) == 2
    assert "--png " in capsys.readouterr().err
    assert main(["grammar", "render", "--out", str(under_a_file)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    out = tmp_path / "new" / "g.pcfg"
    assert main(["grammar", "induce", "--corpus", str(corpus), "--out", str(out)]) == 0
    assert EarleyParser(Grammar.from_file(out)).sentence_probability(("a", "b")) == pytest.approx(
        0.5
    )


def test_cli_rounded_grammar_files_load_with_one_note(tmp_path, capsys):
    rounded = tmp_path / "rounded.pcfg"
    rounded.write_text("S -> 'a' [0.333333] | 'b' [0.333333] | 'c' [0.333333]\n")
    assert main(["grammar", "prefix", "--grammar", str(rounded), "--sentence", "a", "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["sentence_probability"] == pytest.approx(1 / 3, abs=1e-15)
    assert err.count("\n") == 1
    assert "howwhy grammar: note: renormalised 1 nonterminal of" in err
    assert "whose alternatives summed to within 0.01 of 1: S (sum 0.999999)" in err
    off = tmp_path / "off.pcfg"
    off.write_text("S -> 'a' [0.5] | 'b' [0.4]\n")
    png = tmp_path / "off.png"
    for command in (
        ["grammar", "prefix", "--grammar", str(off), "--sentence", "a"],
        ["grammar", "render", "--grammar", str(off), "--out", str(png)],
    ):
        assert main(command) == 2
        err = capsys.readouterr().err
        assert "off.pcfg:1: probabilities of S's alternatives sum to 0.9, not 1" in err
        assert "(tolerance 0.01; --renormalize rescales them)" in err
        assert main(command + ["--renormalize"]) == 0
        assert "renormalised 1 nonterminal of" in capsys.readouterr().err
    assert png.read_bytes()[:4] == b"\x89PNG"
    spaced = tmp_path / "spaced.pcfg"
    spaced.write_text("S -> 'a' [0.5]\n   | 'b c' [0.5]\n")
    assert main(["grammar", "prefix", "--grammar", str(spaced), "--sentence", "a"]) == 2
    assert "spaced.pcfg:2: terminal 'b c' contains whitespace" in capsys.readouterr().err


# ----- issue 15 item 3: a bounded, visible induction ---------------------------------------------
def test_the_search_bounds_end_with_the_best_grammar_so_far():
    corpus = split(TOY)
    full = induce_grammar(corpus, alpha=1.0)
    assert full.converged and full.stopped is None and len(full.steps) >= 2
    one = induce_grammar(corpus, alpha=1.0, max_fragments=1)
    assert one.stopped == "max_fragments" and not one.converged
    assert [vars(s) for s in one.steps] == [vars(full.steps[0])]
    seen = []
    timed = induce_grammar(
        corpus, alpha=1.0, time_budget=1e-9, progress=lambda *args: seen.append(args)
    )
    assert timed.stopped == "time_budget" and timed.steps == []
    assert timed.grammar.to_string() == sentence_list_grammar(corpus).to_string()
    followed = []
    induce_grammar(corpus, alpha=1.0, progress=lambda *args: followed.append(args))
    assert followed[0] == (0, 0, followed[0][2]) and followed[0][2] > 0
    assert {added for added, _, _ in followed} == set(range(len(full.steps) + 1))
    for bad in ({"max_fragments": -1}, {"time_budget": 0.0}, {"time_budget": float("nan")}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            induce_grammar(corpus, **bad)


def test_summary_of_long_sentences_is_quick_and_matches_the_grammar():
    # two 1,500-word sentences: the inside chart of models.grammar took minutes; Earley does not
    words = ("approach", "grasp", "push", "twist", "pull")
    long = [tuple(words[(i * i + j) % 5] for i in range(1_500)) for j in range(2)]
    result = induce_grammar(long, alpha=1.0, max_fragments=0)
    assert result.stopped == "max_fragments" and result.steps == []
    summary = result.summary(long)
    assert summary["initial"]["log_likelihood"] == pytest.approx(2 * math.log(0.5))
    corpus = load_sentences()
    bottle = induce_grammar(corpus, alpha=1.0)
    rows = bottle.summary(corpus)
    assert rows["induced"]["log_likelihood"] == corpus_log_likelihood(bottle.grammar, corpus)
    assert rows["initial"]["log_likelihood"] == corpus_log_likelihood(bottle.initial, corpus)


def test_cli_max_iterations_and_time_budget_say_the_search_stopped(tmp_path, howwhy):
    corpus = tmp_path / "c.txt"
    corpus.write_text("\n".join(TOY) + "\n")
    code, out, err = howwhy("grammar", "induce", "--corpus", str(corpus), "--json")
    payload = json.loads(out)
    assert code == 0 and payload["converged"] is True and payload["stopped"] is None and err == ""
    code, out, err = howwhy(
        "grammar", "induce", "--corpus", str(corpus), "--max-iterations", "1", "--json"
    )
    payload = json.loads(out)
    assert code == 0 and payload["converged"] is False and payload["stopped"] == "max_iterations"
    assert len(payload["steps"]) == 1
    assert err == (
        "howwhy grammar: warning: --max-iterations reached after 1 fragment; the grammar is "
        "the best found so far (the search had not converged)"
    )
    code, out, err = howwhy(
        "grammar",
        "induce",
        "--corpus",
        str(corpus),
        "--time-budget",
        "1e-9",
        "--out",
        str(tmp_path / "g.pcfg"),
    )
    assert code == 0 and "--time-budget ran out after 0 fragments" in err
    assert "not converged: --time-budget ran out after 0 fragments (the best grammar so far)" in out
    code, out, err = howwhy("grammar", "induce", "--corpus", str(corpus), "--time-budget", "0")
    assert code == 2 and "--time-budget 0: must be more than 0 seconds" in err


def test_cli_induce_progress_bar_appears_only_when_asked(tmp_path, howwhy, monkeypatch):
    from howwhy.studies.cli import grammar as grammar_cli

    corpus = tmp_path / "c.txt"
    corpus.write_text("\n".join(TOY) + "\n")
    monkeypatch.setattr(grammar_cli, "PROGRESS_AFTER_S", 0.0)
    code, _, err = howwhy("grammar", "induce", "--corpus", str(corpus), "--progress")
    assert code == 0 and "induce: fragment 1, seed bigrams" in err
    code, _, err = howwhy("grammar", "induce", "--corpus", str(corpus), "--progress", "--quiet")
    assert code == 0 and err == ""
    code, _, err = howwhy("grammar", "induce", "--corpus", str(corpus))  # stderr is no terminal
    assert code == 0 and "induce: fragment 1, seed bigrams: started" in err and "━" not in err

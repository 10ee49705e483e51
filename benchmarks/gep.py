"""Generalized Earley parser: offline throughput and memory, large grammars, online planning.

Throughput: the compiled kernel of howwhy.inference.gep (all children of a prefix in one pass
each, in scaled linear space) against the vectorised numpy implementation it replaced
(``kernel="numpy"``, kept in the module as the reference), on the OpenBottle grammar and the
figure 2.8 grammar with random noisy probability rows (Dirichlet(1), seed 0), T = 1,200 /
10,000 / 100,000 frames; both give the same parse (checked here), and the peak traced memory
of one parse is printed per frame.  Each bottle-grammar row says whether issue 17's goal
(>= 300,000 frames/s at T = 1,200, >= 1,000,000 at T = 10,000 and 100,000) is met, with the
machine's load average at the time.
Against a straightforward pure-Python version of the same recursions too (T <= 10,000).
Large grammar: a generated 5,000-rule, 30-terminal grammar at 1,000 frames, per-prefix cost of
the Earley parser that makes predicted states lazily against one that stores every predicted
state (the parser before; same answers, checked).
The per-prefix running log-sum (blocked linear-space cumsum) is also timed on its own against
np.logaddexp.accumulate, which it replaces.
Command line (``python benchmarks/gep.py cli``): the whole `howwhy gep parse --probs P.csv
--json` call, a fresh process each time (best of 3 wall-clock runs), at T = 1,200 and 100,000
frames of the bottle grammar, against the command's former code path run the same way
(benchmarks/_gep_cli_baseline.py: the csv module's reader, the numba row-sum check, every
per-frame table in the JSON); also with ``--frames`` (the tables written, as before), and
for a matrix with a malformed row, which both refuse.
Online: one planning step (eq. 2.7) of howwhy.inference.gep_online.OnlinePlanner with its
prefix cache, against the same step recomputing the Earley chart of the whole history.
"""

from __future__ import annotations

import heapq
import math
import os
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import harness
import numpy as np

from howwhy.inference.earley import EarleyParser
from howwhy.inference.gep import GeneralizedEarleyParser, log_cumsum_exp
from howwhy.inference.gep_online import OnlinePlanner
from howwhy.models.grammar import Grammar, Rule, load_bottle_grammar
from howwhy.sims.bottle.openbottle import load_sentences


def _logaddexp(x: float, y: float) -> float:
    if x == -math.inf:
        return y
    if y == -math.inf:
        return x
    top = max(x, y)
    return top + math.log(math.exp(x - top) + math.exp(y - top))


def python_parse(parser: EarleyParser, y: np.ndarray) -> tuple[tuple[int, ...], float]:
    """The same best-first GEP with the per-frame recursions as plain Python loops."""
    frames, terminals = len(y), len(parser.terminals)
    log_y = [
        [math.log(y[t][k]) if y[t][k] > 0 else -math.inf for t in range(frames)]
        for k in range(terminals)
    ]
    parsing = {(): [-math.inf] * frames}
    heap = [(-0.0, 0, ())]
    best, best_value, pushed = (), -math.inf, 1
    while heap:
        bound, _, node = heapq.heappop(heap)
        if -bound <= best_value:
            break
        law = parser.next_distribution_codes(node)
        if node and parsing[node][-1] > best_value:
            best, best_value = node, parsing[node][-1]
        for k in range(terminals):
            if law[k] <= 0:
                continue
            log_g, row, parent = math.log(law[k]), log_y[k], parsing[node]
            values, previous, prefix = [], -math.inf, -math.inf
            for t in range(frames):
                if node:
                    start = log_g + parent[t - 1] if t else -math.inf
                else:
                    start = log_g if t == 0 else -math.inf
                prefix = _logaddexp(prefix, start + row[t])
                previous = row[t] + _logaddexp(previous, start)
                values.append(previous)
            child = node + (k,)
            parsing[child] = values
            if prefix > -math.inf:
                heapq.heappush(heap, (-prefix, pushed, child))
            pushed += 1
    return best, best_value


FIGURE_2_8 = "S -> 'grasp' X [1.0]\nX -> 'push' 'twist' 'pull' [0.6] | 'pinch' 'twist' 'pull' [0.4]"


def _peak_bytes(fn) -> int:
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def _same_parse(a, b) -> None:
    assert a.best == b.best and a.segmentation == b.segmentation
    assert set(a.log_prefix_probability) == set(b.log_prefix_probability)
    for key, value in a.log_prefix_probability.items():
        assert math.isclose(value, b.log_prefix_probability[key], rel_tol=1e-9, abs_tol=1e-9)
        np.testing.assert_allclose(
            a.log_parsing_probability[key], b.log_parsing_probability[key], rtol=1e-9, atol=1e-9
        )


# Issue 17's throughput goals on the bottle grammar (frames per second, by T).
GOALS = {1_200: 300_000, 10_000: 1_000_000, 100_000: 1_000_000}


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min)"


def offline(name: str, grammar: Grammar, python_baseline: bool, goals=None) -> None:
    compiled = GeneralizedEarleyParser(grammar)
    reference = GeneralizedEarleyParser(grammar, compiled.parser, kernel="numpy")
    rng = np.random.default_rng(0)
    terminals = len(grammar.terminals)
    for frames in (1_200, 10_000, 100_000):
        y = rng.dirichlet(np.ones(terminals), size=frames)
        result = compiled.parse(y)  # compiles the kernels and warms the shared Earley cache
        _same_parse(result, reference.parse(y))
        repeat = 5 if frames < 100_000 else 3
        fast = harness.best_time(lambda y=y: compiled.parse(y), repeat=repeat)
        slow = harness.best_time(lambda y=y: reference.parse(y), repeat=repeat)
        # a new parser object for the memory peak: one that has parsed before keeps its scratch
        # (transposed y, Viterbi rows), which a second parse would not count
        peak_fast = _peak_bytes(
            lambda y=y: GeneralizedEarleyParser(grammar, compiled.parser).parse(y)
        )
        peak_slow = _peak_bytes(
            lambda y=y: GeneralizedEarleyParser(grammar, compiled.parser, kernel="numpy").parse(y)
        )
        evaluated = len(result.log_prefix_probability)
        harness.report(
            f"{name} offline parse T={frames}",
            fast,
            slow,
            "numpy reference (the implementation before)",
            f"{evaluated} prefixes; {frames / fast:,.0f} frames/s vs {frames / slow:,.0f}; "
            f"peak {peak_fast / frames:.0f} B/frame vs {peak_slow / frames:.0f}",
        )
        if goals:
            verdict = "met" if frames / fast >= goals[frames] else "NOT met"
            cpu = harness.best_time(lambda y=y: compiled.parse(y), repeat, clock=time.thread_time)
            # a parser object that has not parsed before maps all its memory fresh
            first = harness.best_time(
                lambda y=y: GeneralizedEarleyParser(grammar, compiled.parser).parse(y), repeat
            )
            print(
                f"  goal >= {goals[frames]:,} frames/s at T={frames}: {verdict} "
                f"({frames / fast:,.0f} wall-clock, parsing again; {frames / cpu:,.0f} per "
                f"second of this thread's CPU time, which other jobs inflate less; "
                f"{frames / first:,.0f} as a new parser object's first parse; {_load()})"
            )
        if python_baseline and frames <= 10_000:
            best, value = python_parse(compiled.parser, y)
            assert best == tuple(grammar.terminals.index(s) for s in result.best)
            assert math.isclose(value, result.log_probability, rel_tol=1e-9)
            loops = harness.best_time(lambda y=y: python_parse(compiled.parser, y), repeat=1)
            harness.report(
                f"{name} offline parse T={frames}",
                fast,
                loops,
                "pure-Python recursions",
                f"a K*T*T table would be {terminals * frames**2 * 8 / 2**20:,.0f} MiB",
            )


def generated_grammar(rules: int = 5_000, terminals: int = 30, per: int = 5, seed: int = 0):
    """A random consistent PCFG: ``rules // per`` nonterminals of ``per`` rules each, right
    sides of 1-3 symbols, a nonterminal with probability 0.4 (one of the next 40, so the
    grammar is acyclic), every nonterminal reachable (its predecessor's first rule uses it)."""
    rng = np.random.default_rng(seed)
    count = rules // per
    names = [f"N{i}" for i in range(count)]
    words = [f"t{j}" for j in range(terminals)]
    made = []
    for i in range(count):
        probabilities = rng.dirichlet(np.ones(per))
        for r in range(per):
            rhs, terminal = [], []
            for _ in range(int(rng.integers(1, 4))):
                if i + 1 < count and rng.random() < 0.4:
                    rhs.append(names[int(rng.integers(i + 1, min(count, i + 40)))])
                    terminal.append(False)
                else:
                    rhs.append(words[int(rng.integers(terminals))])
                    terminal.append(True)
            if r == 0 and i + 1 < count and names[i + 1] not in rhs:
                rhs.append(names[i + 1])
                terminal.append(False)
            made.append(Rule(names[i], tuple(rhs), tuple(terminal), float(probabilities[r])))
    return Grammar(made, "<generated>")


class EagerEarleyParser(EarleyParser):
    """The Earley parser before: every predicted state stored in its chart set."""

    def __init__(self, grammar: Grammar):
        super().__init__(grammar)
        rules, lhs = grammar.rules, self._lhs
        self._predict = [
            [
                (index, float(self._r_left[z, lhs[index]]) * rule.probability)
                for index, rule in enumerate(rules)
                if self._r_left[z, lhs[index]] > 0
            ]
            for z in range(len(grammar.nonterminals))
        ]
        self._root.sources = None
        self._eager_predict(self._root, 0, [((self._dummy, 0, 0), 1.0)])

    def _predict_into(self, chart) -> None:
        pass  # _step below predicts eagerly

    def _step(self, previous, code, path):
        chart = super()._step(previous, code, path)
        sources = [(k, chart.alpha[k]) for keys in chart.waiting.values() for k in keys]
        self._eager_predict(chart, len(path), sources)
        return chart

    def _eager_predict(self, chart, position, sources) -> None:
        for (rule, dot, _), alpha in sources:
            z = -self._next[rule][dot] - 1
            for predicted, weight in self._predict[z]:
                key = (predicted, 0, position)
                if key in chart.alpha:
                    chart.alpha[key] += alpha * weight
                else:
                    self._add(chart, key, alpha * weight, self._probability[predicted])


def large_grammar(max_prefixes: int = 200) -> None:
    grammar = generated_grammar()
    y = np.random.default_rng(1).dirichlet(np.ones(len(grammar.terminals)), size=1_000)
    timings = {}
    for name, make in (("lazy", EarleyParser), ("eager", EagerEarleyParser)):
        started = time.perf_counter()
        gep = GeneralizedEarleyParser(grammar, make(grammar))
        built = time.perf_counter() - started
        started = time.perf_counter()
        result = gep.parse(y, max_prefixes=max_prefixes)
        timings[name] = (built, (time.perf_counter() - started) / max_prefixes, result)
    _same_parse(timings["lazy"][2], timings["eager"][2])
    harness.report(
        f"{len(grammar.rules)}-rule {len(grammar.terminals)}-terminal grammar, T=1000, per prefix",
        timings["lazy"][1],
        timings["eager"][1],
        "storing every predicted state",
        f"{max_prefixes} prefixes, one cold cache each; parser set-up "
        f"{timings['lazy'][0]:.1f} s vs {timings['eager'][0]:.1f} s",
    )


def scan():
    # offsets shaped like a parse's: drifting upward by a few nats per frame, some -inf at the start
    x = np.cumsum(np.random.default_rng(2).normal(2.6, 3.0, 100_000))
    x[:3] = -np.inf
    assert np.allclose(log_cumsum_exp(x)[3:], np.logaddexp.accumulate(x)[3:], rtol=1e-12)
    fast = harness.best_time(lambda: log_cumsum_exp(x), repeat=20)
    slow = harness.best_time(lambda: np.logaddexp.accumulate(x), repeat=20)
    harness.report("running log-sum T=100000", fast, slow, "np.logaddexp.accumulate")


def online(grammar):
    sentences = sorted(set(load_sentences()), key=len)
    longest = sentences[-1]
    rng = np.random.default_rng(1)
    rows = [
        dict(zip(grammar.terminals, rng.dirichlet(np.ones(len(grammar.terminals))), strict=True))
        for _ in range(len(longest) + 1)
    ]
    planner = OnlinePlanner(grammar)

    def run_cached():
        planner.reset()
        for action, q in zip(longest, rows, strict=False):
            planner.next_action_distribution(q)
            planner.observe(action)

    uncached = OnlinePlanner(grammar)

    def run_uncached():
        uncached.reset()
        for action, q in zip(longest, rows, strict=False):
            uncached.parser.clear_cache()
            uncached.next_action_distribution(q)
            uncached.observe(action)

    run_cached()
    steps = len(longest)
    fast = harness.best_time(run_cached, repeat=20) / steps
    slow = harness.best_time(run_uncached, repeat=20) / steps
    harness.report(
        "online planning step",
        fast,
        slow,
        "reparsing the history each step",
        f"{steps}-action sentence, mean per step",
    )
    # per-step cost against history length, with a cold cache for each new prefix (best of 5)
    times = [float("inf")] * len(longest)
    for _ in range(5):
        fresh = OnlinePlanner(grammar)
        for step, (action, q) in enumerate(zip(longest, rows, strict=False)):
            started = time.perf_counter()
            fresh.next_action_distribution(q)
            fresh.observe(action)
            times[step] = min(times[step], time.perf_counter() - started)
    print(
        "online step (cold cache, best of 5) by history length: "
        + ", ".join(f"{i}: {t * 1e3:.3f} ms" for i, t in enumerate(times))
    )


_CLI = "import sys; from howwhy.studies.cli.main import main; sys.exit(main(sys.argv[1:]))"


def _wall(command: list[str], repeat: int = 3, refused: bool = False) -> float:
    """The fastest of ``repeat`` wall-clock runs of a command, output discarded; ``refused``:
    the command must fail (a malformed input), else succeed."""
    best = float("inf")
    for _ in range(repeat):
        started = time.perf_counter()
        done = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        best = min(best, time.perf_counter() - started)
        if (done.returncode != 0) != refused:
            raise SystemExit(f"{' '.join(command)}: exit status {done.returncode}")
    return best


def cli(grammar: Grammar) -> None:
    """`howwhy gep parse --json` start to finish in a fresh process, against its former path."""
    here = Path(__file__).resolve().parent
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as folder:
        for frames in (1_200, 100_000):
            probs = Path(folder) / f"p{frames}.csv"
            y = rng.dirichlet(np.ones(len(grammar.terminals)), size=frames)
            with probs.open("w") as handle:
                handle.write(",".join(grammar.terminals) + "\n")
                np.savetxt(handle, y, delimiter=",", fmt="%.6f")
            command = [sys.executable, "-c", _CLI, "gep", "parse", "--probs", str(probs), "--json"]
            baseline = [sys.executable, str(here / "_gep_cli_baseline.py"), str(probs)]
            _wall(baseline, 1)  # numba's cache of the baseline's row-sum check
            old = _wall(baseline)
            harness.report(
                "gep parse --json", _wall(command), old, "former path", f"T = {frames:,}"
            )
            harness.report(
                "gep parse --json --frames",
                _wall(command + ["--frames"]),
                old,
                "former path",
                f"T = {frames:,}, per-frame tables written",
            )
        # a malformed row (sums to 1.5) is refused: now before the compiled kernels load
        bad = Path(folder) / "bad.csv"
        rows = probs.read_text().splitlines()
        rows[len(rows) // 2] = ",".join(["0.5"] * 3 + ["0"] * (len(grammar.terminals) - 3))
        bad.write_text("\n".join(rows) + "\n")
        command = [sys.executable, "-c", _CLI, "gep", "parse", "--probs", str(bad), "--json"]
        baseline = [sys.executable, str(here / "_gep_cli_baseline.py"), str(bad)]
        harness.report(
            "gep parse, a malformed row refused",
            _wall(command, refused=True),
            _wall(baseline, refused=True),
            "former path",
            f"T = {frames:,}",
        )
    print(_load())


def main(argv: list[str]) -> None:
    """``python benchmarks/gep.py``: everything; ``python benchmarks/gep.py offline``: only the
    offline throughput rows (the goals), without the pure-Python baseline; ``... cli``: only
    the command-line timings."""
    if argv not in ([], ["offline"], ["cli"]):
        raise SystemExit(f"usage: python benchmarks/gep.py [offline | cli], got {' '.join(argv)!r}")
    only_offline = argv == ["offline"]
    grammar = load_bottle_grammar()
    if argv == ["cli"]:
        cli(grammar)
        return
    print(f"OpenBottle grammar: {len(grammar.rules)} rules, {len(grammar.terminals)} terminals")
    print(_load())
    offline("bottle grammar", grammar, python_baseline=not only_offline, goals=GOALS)
    offline("figure 2.8 grammar", Grammar.from_string(FIGURE_2_8), python_baseline=False)
    if only_offline:
        return
    large_grammar()
    scan()
    online(grammar)
    cli(grammar)


if __name__ == "__main__":
    main(sys.argv[1:])

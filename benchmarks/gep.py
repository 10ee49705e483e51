"""Generalized Earley parser: offline throughput and memory, online planning latency.

Offline: the OpenBottle grammar against random T x K probability matrices (T = 100 ... 100,000),
the vectorised log-space scans of howwhy.inference.gep against a straightforward pure-Python version
of the same recursions (a loop over t per prefix, same search, same grammar transitions).
Memory is the peak traced allocation of one parse, next to what a K x T x T table would take.
The per-prefix running log-sum (blocked linear-space cumsum) is also timed on its own against
np.logaddexp.accumulate, which it replaces.
Online: one planning step (eq. 2.7) of howwhy.inference.gep.OnlinePlanner with its prefix cache,
against the same step recomputing the Earley chart of the whole history.
"""

from __future__ import annotations

import heapq
import math
import time
import tracemalloc

import harness
import numpy as np

from howwhy.inference.earley import EarleyParser
from howwhy.inference.gep import GeneralizedEarleyParser, OnlinePlanner, log_cumsum_exp
from howwhy.models.grammar import load_bottle_grammar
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


def offline(grammar):
    gep = GeneralizedEarleyParser(grammar)
    rng = np.random.default_rng(0)
    terminals = len(grammar.terminals)
    rates = []
    for frames in (100, 1_000, 10_000, 100_000):
        y = rng.dirichlet(np.ones(terminals), size=frames)
        result = gep.parse(y)  # warms the shared Earley cache
        best, value = python_parse(gep.parser, y)
        assert best == tuple(grammar.terminals.index(s) for s in result.best)
        assert math.isclose(value, result.log_probability, rel_tol=1e-9)
        fast = harness.best_time(lambda y=y: gep.parse(y), repeat=5)
        slow = harness.best_time(
            lambda y=y: python_parse(gep.parser, y), repeat=3 if frames <= 10_000 else 1
        )
        tracemalloc.start()
        gep.parse(y)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        evaluated = len(result.log_prefix_probability)
        harness.report(
            f"offline parse T={frames}",
            fast,
            slow,
            "pure-Python recursions",
            f"{evaluated} prefixes; {frames / fast:,.0f} frames/s vs {frames / slow:,.0f}; "
            f"peak {peak / 2**20:.1f} MiB = {peak / frames:.0f} B/frame; "
            f"a K*T*T table would be {terminals * frames**2 * 8 / 2**20:,.0f} MiB",
        )
        rates.append(frames / fast)
    print(
        f"throughput T=1,000 -> T=100,000: {rates[1]:,.0f} -> {rates[3]:,.0f} frames/s "
        "(equal throughput would mean time linear in T)"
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


def main():
    grammar = load_bottle_grammar()
    print(f"OpenBottle grammar: {len(grammar.rules)} rules, {len(grammar.terminals)} terminals")
    offline(grammar)
    scan()
    online(grammar)


if __name__ == "__main__":
    main()

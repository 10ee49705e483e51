"""Benchmark convention: every script times a candidate and a baseline in the same run.

Machines here are noisy, so a figure is only meaningful next to a baseline measured seconds
apart on the same machine: scripts print both and their ratio, and never assert on time.
Run one with `python benchmarks/<name>.py`, or all with `make bench`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

# Let `python benchmarks/x.py` import the project from a checkout without installing it.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def best_time(
    fn: Callable[[], object], repeat: int = 5, clock: Callable[[], float] = time.perf_counter
) -> float:
    """The fastest of ``repeat`` timings of ``fn()`` in seconds (least noisy); wall clock by
    default, ``clock=time.thread_time`` for this thread's CPU time (time spent descheduled by a
    busy machine not counted)."""
    times = []
    for _ in range(repeat):
        started = clock()
        fn()
        times.append(clock() - started)
    return min(times)


def report(name: str, candidate_s: float, baseline_s: float, baseline_name: str, work: str = ""):
    """Print one result line: both timings and the speed-up of the candidate."""
    ratio = baseline_s / candidate_s if candidate_s > 0 else float("inf")
    extra = f" ({work})" if work else ""
    print(
        f"{name}{extra}: {candidate_s * 1e3:.2f} ms vs {baseline_name} {baseline_s * 1e3:.2f} ms"
        f" -> {ratio:.2f}x"
    )
    return ratio

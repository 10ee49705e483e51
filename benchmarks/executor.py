"""Local process pool vs in-process serial execution of CPU-bound study units."""

from __future__ import annotations

import os

import harness  # noqa: F401  (sets sys.path)
import numpy as np

from howwhy.studies.run.executor import LocalExecutor


def unit(seed: int) -> float:
    """A CPU-bound unit: eigenvalues of random symmetric matrices."""
    rng = np.random.default_rng(seed)
    total = 0.0
    for _ in range(40):
        a = rng.normal(size=(120, 120))
        total += float(np.linalg.eigvalsh(a + a.T).max())
    return total


def main():
    workers = os.cpu_count() or 1
    units = [(seed,) for seed in range(4 * workers)]
    serial = LocalExecutor(workers=1)
    pool = LocalExecutor(workers=workers)
    list(pool.run(unit, units[:workers]))  # start the workers before timing
    try:
        serial_s = harness.best_time(lambda: list(serial.run(unit, units)), repeat=3)
        pool_s = harness.best_time(lambda: list(pool.run(unit, units)), repeat=3)
    finally:
        pool.close()
    harness.report(
        f"local pool, {workers} workers", pool_s, serial_s, "serial", f"{len(units)} units"
    )


if __name__ == "__main__":
    main()

"""One interface for running independent study units: a local process pool, or Ray.

A unit is a call ``fn(*args)`` of a module-level function whose arguments and result pickle.
``Executor.run(fn, argument_tuples)`` yields ``(index, result)`` as units finish (in any order),
so a study can write each finished unit to disk at once.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

EXECUTOR_KINDS = ("local", "ray")


class Executor:
    """Runs ``fn(*args)`` for each argument tuple and yields ``(index, result)``."""

    kind = "abstract"

    def run(self, fn: Callable[..., Any], arguments: Iterable[tuple]) -> Iterator[tuple[int, Any]]:
        raise NotImplementedError

    def close(self) -> None:
        """Release workers; the executor may not be used afterwards."""

    def describe(self) -> dict:
        return {"kind": self.kind}


class LocalExecutor(Executor):
    """A process pool on this machine; ``workers=1`` runs units in this process (no pickling).

    Workers are spawned rather than forked: forking a process that has already started JAX's or
    torch's thread pools can deadlock.
    """

    kind = "local"

    def __init__(self, workers: int | None = None):
        if workers is None:
            workers = os.cpu_count() or 1
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def run(self, fn, arguments):
        arguments = list(arguments)
        if self.workers == 1 or len(arguments) <= 1:
            for index, args in enumerate(arguments):
                yield index, fn(*args)
            return
        if self._pool is None:
            context = multiprocessing.get_context("spawn")
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=context)
        futures = {self._pool.submit(fn, *args): index for index, args in enumerate(arguments)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield futures[future], future.result()

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def describe(self):
        return {"kind": self.kind, "workers": self.workers}


class RayExecutor(Executor):
    """Ray tasks, on a local Ray started here or on a cluster at ``address``."""

    kind = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None):
        try:
            import ray
        except ImportError as error:
            raise RuntimeError(
                "the ray executor needs Ray: pip install 'howwhy[distributed]'"
            ) from error
        self._ray = ray
        self.address = address
        if not ray.is_initialized():
            # a Ray started here listens on loopback only
            options = (
                {"address": address}
                if address
                else {"num_cpus": num_cpus, "_node_ip_address": "127.0.0.1"}
            )
            ray.init(include_dashboard=False, log_to_driver=False, **options)

    def run(self, fn, arguments):
        ray = self._ray
        remote = ray.remote(fn)
        refs = {remote.remote(*args): index for index, args in enumerate(arguments)}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield refs[ref], ray.get(ref)

    def describe(self):
        return {"kind": self.kind, "address": self.address}


def make_executor(kind: str = "local", workers: int | None = None, address: str | None = None):
    """The executor named by `--executor`, `--workers` and `--address`."""
    if kind == "local":
        return LocalExecutor(workers)
    if kind == "ray":
        return RayExecutor(address=address, num_cpus=workers)
    raise ValueError(f"unknown executor {kind!r} (choose from {', '.join(EXECUTOR_KINDS)})")

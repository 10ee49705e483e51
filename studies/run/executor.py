"""One interface for running independent study units: a local process pool, or Ray.

A unit is a call ``fn(*args)`` of a module-level function whose arguments and result pickle.
``Executor.run(fn, argument_tuples)`` yields ``(index, result)`` as units finish (in any order),
so a study can write each finished unit to disk at once. Results travel back as values (never
as paths on a worker's disk), so a cluster needs no shared file system. A unit that raises is
retried (``retries`` times); one that still fails does not stop the others: once every other
unit has been yielded, `UnitsFailed` names the failed ones, and a resumed run reruns only them.
"""

from __future__ import annotations

import contextlib
import importlib
import multiprocessing
import os
import shutil
import tempfile
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

EXECUTOR_KINDS = ("local", "ray")
# The distribution's four packages: what `RayExecutor` ships to nodes that lack the project.
PACKAGES = ("models", "inference", "sims", "studies")
# `--executor ray` without an option of its own: how the driver names itself to the cluster
# (a cluster whose nodes advertise 127.0.0.1 needs a driver that does too) and whether the
# code is shipped ("code", the default) or already installed on every node ("installed").
NODE_IP_VARIABLE = "HOWWHY_RAY_NODE_IP"
SHIP_VARIABLE = "HOWWHY_RAY_SHIP"
SHIP_CHOICES = ("code", "installed")


class UnitsFailed(RuntimeError):
    """Units that failed after their retries; every other unit's result was yielded first."""

    def __init__(self, failures: dict[int, str]):
        self.failures = failures
        first = next(iter(failures.values())).strip().splitlines()[-1]
        super().__init__(
            f"{len(failures)} unit(s) failed after retries (indices {sorted(failures)}); the "
            f"others finished and are kept, so resuming reruns only these. First error: {first}"
        )


class Executor:
    """Runs ``fn(*args)`` for each argument tuple and yields ``(index, result)``."""

    kind = "abstract"

    def run(self, fn: Callable[..., Any], arguments: Iterable[tuple]) -> Iterator[tuple[int, Any]]:
        raise NotImplementedError

    def close(self) -> None:
        """Release workers; the executor may not be used afterwards."""

    def describe(self) -> dict:
        return {"kind": self.kind}


def _describe_error(error: BaseException) -> str:
    return "".join(traceback.format_exception(type(error), error, error.__traceback__))


class LocalExecutor(Executor):
    """A process pool on this machine; ``workers=1`` runs units in this process (no pickling).

    Workers are spawned rather than forked: forking a process that has already started JAX's or
    torch's thread pools can deadlock.
    """

    kind = "local"

    def __init__(self, workers: int | None = None, retries: int = 1):
        if workers is None:
            workers = os.cpu_count() or 1
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        if retries < 0:
            raise ValueError(f"retries must be at least 0, got {retries}")
        self.workers = workers
        self.retries = retries
        self._pool: ProcessPoolExecutor | None = None

    def run(self, fn, arguments):
        arguments = list(arguments)
        failures: dict[int, str] = {}
        if self.workers == 1 or len(arguments) <= 1:
            for index, args in enumerate(arguments):
                for attempt in range(self.retries + 1):
                    try:
                        result = fn(*args)
                    except Exception as error:  # noqa: BLE001 (reported in UnitsFailed)
                        if attempt == self.retries:
                            failures[index] = _describe_error(error)
                        continue
                    yield index, result
                    break
        else:
            yield from self._run_pool(fn, arguments, failures)
        if failures:
            raise UnitsFailed(failures)

    def _run_pool(self, fn, arguments, failures):
        if self._pool is None:
            context = multiprocessing.get_context("spawn")
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=context)
        futures = {self._pool.submit(fn, *args): (index, 0) for index, args in enumerate(arguments)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                index, attempt = futures.pop(future)
                error = future.exception()
                if error is None:
                    yield index, future.result()
                elif attempt < self.retries:
                    retry = self._pool.submit(fn, *arguments[index])
                    futures[retry] = (index, attempt + 1)
                    pending.add(retry)
                else:
                    failures[index] = _describe_error(error)

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def describe(self):
        return {"kind": self.kind, "workers": self.workers, "retries": self.retries}


def stage_project(folder: Path) -> Path:
    """Copy the installed howwhy packages into ``folder/howwhy`` (for Ray's ``py_modules``).

    Works for an editable install (the four packages live in the checkout's top-level folders)
    and a wheel install alike; bytecode caches are left out.
    """
    staged = Path(folder) / "howwhy"
    for name in PACKAGES:
        source = Path(importlib.import_module(f"howwhy.{name}").__path__[0])
        shutil.copytree(
            source, staged / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
        )
    return staged


class RayExecutor(Executor):
    """Ray tasks, on a local Ray started here or on a cluster at ``address``.

    ``ship="code"`` sends the howwhy packages to every node through the job's ``runtime_env``
    (``py_modules``; the nodes need the dependencies, e.g. from ``pip install howwhy``'s
    requirements, but not the project); ``ship="installed"`` assumes every node has howwhy
    installed. ``node_ip_address`` is the address this driver gives the cluster (127.0.0.1 for
    a cluster on one machine whose nodes advertise loopback). ``retries``: how often a unit
    that raises is rerun (Ray's ``max_retries`` with ``retry_exceptions``; a node that dies
    is retried too).
    """

    kind = "ray"

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = None,
        node_ip_address: str | None = None,
        ship: str = "code",
        retries: int = 1,
    ):
        try:
            import ray
        except ImportError as error:
            raise RuntimeError(
                "the ray executor needs Ray: pip install 'howwhy[distributed]'"
            ) from error
        if ship not in SHIP_CHOICES:
            raise ValueError(f"ship: {ship!r} is not one of {', '.join(SHIP_CHOICES)}")
        self._ray = ray
        self.address = address
        self.ship = ship
        self.retries = retries
        self._staging: tempfile.TemporaryDirectory | None = None
        self._runtime_env: dict | None = None
        if not ray.is_initialized():
            options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address:
                options["address"] = address
                if node_ip_address:
                    options["_node_ip_address"] = node_ip_address
            else:  # a Ray started here listens on loopback only
                options |= {"num_cpus": num_cpus, "_node_ip_address": "127.0.0.1"}
            if ship == "code":
                # py_modules from a local folder are uploaded at the job level only
                options["runtime_env"] = self.runtime_env()
            if address and _is_loopback(node_ip_address):
                with _loopback_bootstrap(ray):
                    ray.init(**options)
            else:
                ray.init(**options)

    def runtime_env(self) -> dict | None:
        """The job's ``runtime_env``: the staged packages, or None when nodes have howwhy.

        Given to ``ray.init`` when this executor connects; a driver that connected Ray itself
        passes it (or its own) there, since Ray uploads local folders at the job level only.
        """
        if self.ship == "installed":
            return None
        if self._runtime_env is None:
            self._staging = tempfile.TemporaryDirectory(prefix="howwhy-ray-")
            staged = stage_project(Path(self._staging.name))
            self._runtime_env = {"py_modules": [str(staged)]}
        return self._runtime_env

    def run(self, fn, arguments):
        ray = self._ray
        remote = ray.remote(fn).options(max_retries=self.retries, retry_exceptions=True)
        refs = {remote.remote(*args): index for index, args in enumerate(arguments)}
        pending = list(refs)
        failures: dict[int, str] = {}
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    result = ray.get(ref)
                except Exception as error:  # noqa: BLE001 (Ray wraps the unit's own error)
                    failures[refs[ref]] = str(error)
                    continue
                yield refs[ref], result
        if failures:
            raise UnitsFailed(failures)

    def close(self):
        if self._staging is not None:
            self._staging.cleanup()
            self._staging = None

    def describe(self):
        return {
            "kind": self.kind,
            "address": self.address,
            "ship": self.ship,
            "retries": self.retries,
        }


def _is_loopback(host: str | None) -> bool:
    return bool(host) and (host == "localhost" or host.startswith("127.") or host == "::1")


@contextlib.contextmanager
def _loopback_bootstrap(ray):
    """Let ``ray.init`` dial a loopback cluster address as given.

    Ray rewrites a bootstrap address of 127.0.0.1 / localhost to this machine's outward address
    before it connects (``ray._private.services.resolve_ip_for_localhost``), which fails for a
    cluster whose nodes listen on loopback and sends the traffic off loopback; for a driver
    that names itself 127.0.0.1 that rewrite is switched off while it connects.
    """
    services = ray._private.services
    original = services.resolve_ip_for_localhost
    services.resolve_ip_for_localhost = lambda host: host
    try:
        yield
    finally:
        services.resolve_ip_for_localhost = original


def make_executor(kind: str = "local", workers: int | None = None, address: str | None = None):
    """The executor named by `--executor`, `--workers` and `--address` (Ray: the driver's node
    address and the shipping mode from HOWWHY_RAY_NODE_IP and HOWWHY_RAY_SHIP)."""
    if kind == "local":
        return LocalExecutor(workers)
    if kind == "ray":
        ship = os.environ.get(SHIP_VARIABLE, "code")
        if ship not in SHIP_CHOICES:
            raise ValueError(f"{SHIP_VARIABLE}={ship!r}: choose from {', '.join(SHIP_CHOICES)}")
        return RayExecutor(
            address=address,
            num_cpus=workers,
            node_ip_address=os.environ.get(NODE_IP_VARIABLE) or None,
            ship=ship,
        )
    raise ValueError(f"unknown executor {kind!r} (choose from {', '.join(EXECUTOR_KINDS)})")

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
import math
import multiprocessing
import os
import shutil
import socket
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Protocol

EXECUTOR_KINDS = ("local", "ray")
# The distribution's four packages: what `RayExecutor` ships to nodes that lack the project.
PACKAGES = ("models", "inference", "sims", "studies")
# `--executor ray` without an option of its own: how the driver names itself to the cluster
# (by default 127.0.0.1 for a loopback --address, Ray's choice otherwise), whether the code is
# shipped ("code", the default) or already installed on every node ("installed"), and how
# many seconds a cluster address may take to answer before the run is refused.
NODE_IP_VARIABLE = "HOWWHY_RAY_NODE_IP"
SHIP_VARIABLE = "HOWWHY_RAY_SHIP"
SHIP_CHOICES = ("code", "installed")
CONNECT_TIMEOUT_VARIABLE = "HOWWHY_RAY_CONNECT_TIMEOUT"
CONNECT_TIMEOUT = 30.0
LOOPBACK = "127.0.0.1"
# HTTP/2's client connection preface and an empty SETTINGS frame (RFC 9113, section 3.4): a
# gRPC server such as Ray's GCS or Ray Client server answers with a SETTINGS frame (type 4).
HTTP2_GREETING = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
SETTINGS_FRAME = 4


class UnitsFailed(RuntimeError):
    """Units that failed after their retries; every other unit's result was yielded first.

    Parameters
    ----------
    failures : dict of int to str
        Each failed unit's index and its error (a traceback).
    """

    def __init__(self, failures: dict[int, str]):
        self.failures = failures
        first = next(iter(failures.values())).strip().splitlines()[-1]
        super().__init__(
            f"{len(failures)} unit(s) failed after retries (indices {sorted(failures)}); the "
            f"others finished and are kept, so resuming reruns only these. First error: {first}"
        )


class Executor(Protocol):
    """Where a study's units run (`LocalExecutor`, `RayExecutor`; `make_executor` picks one).

    ``run`` calls ``fn(*args)`` for each argument tuple and yields ``(index, result)`` as each
    finishes, in any order (index: the tuple's position); a unit that still fails after its
    retries is reported, once the others have finished, as `UnitsFailed`. ``close`` releases
    the workers (the executor may not be used afterwards); ``describe`` is what config.json
    records of it (its ``kind`` and settings).
    """

    def run(self, fn: Callable[..., Any], arguments: Iterable[tuple]) -> Iterator[tuple[int, Any]]:
        """Run ``fn(*args)`` for each argument tuple.

        Parameters
        ----------
        fn : callable
            The unit function (picklable for a pool or Ray).
        arguments : iterable of tuple
            One argument tuple per unit.

        Yields
        ------
        tuple of (int, Any)
            ``(index, result)`` as each unit finishes, in any order.

        Raises
        ------
        UnitsFailed
            Once the others have finished, when units still fail after their retries.
        """
        ...

    def close(self) -> None:
        """Release the workers; the executor may not be used afterwards."""
        ...

    def describe(self) -> dict[str, Any]:
        """Return what config.json records of the executor: its ``kind`` and settings."""
        ...


def _describe_error(error: BaseException) -> str:
    return "".join(traceback.format_exception(type(error), error, error.__traceback__))


class LocalExecutor(Executor):
    """A process pool on this machine; ``workers=1`` runs units in this process (no pickling).

    Workers are spawned rather than forked: forking a process that has already started JAX's or
    torch's thread pools can deadlock.

    Parameters
    ----------
    workers : int, optional
        Worker processes, at least 1; None: the machine's CPU count.
    retries : int
        How often a unit that raises is rerun, at least 0.

    Raises
    ------
    ValueError
        When ``workers`` or ``retries`` is out of range.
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
        """Run the units here or in the pool (see ``Executor.run``).

        Parameters
        ----------
        fn : callable
            The unit function.
        arguments : iterable of tuple
            One argument tuple per unit.

        Yields
        ------
        tuple of (int, Any)
            ``(index, result)`` as each unit finishes.

        Raises
        ------
        UnitsFailed
            When units still fail after their retries.
        """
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
        """Shut the process pool down, cancelling what has not started."""
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def describe(self):
        """Return ``kind``, ``workers`` and ``retries``, for config.json."""
        return {"kind": self.kind, "workers": self.workers, "retries": self.retries}


def stage_project(folder: Path) -> Path:
    """Copy the installed howwhy packages into ``folder/howwhy`` (for Ray's ``py_modules``).

    Works for an editable install (the four packages live in the checkout's top-level folders)
    and a wheel install alike; bytecode caches are left out.

    Parameters
    ----------
    folder : pathlib.Path
        Where to stage the packages.

    Returns
    -------
    pathlib.Path
        ``folder/howwhy``.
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
    installed. A Ray started here registers and listens on 127.0.0.1 only.
    ``node_ip_address`` is the address this driver gives the cluster (default: 127.0.0.1 for
    a loopback ``address``, Ray's own choice otherwise). A cluster address must answer as a
    gRPC server within ``connect_timeout`` seconds, or RuntimeError says so; Ray then gets one
    connect attempt. ``retries``: how often a unit that raises is rerun (Ray's
    ``max_retries`` with ``retry_exceptions``; a node that dies is retried too). ``close``
    disconnects (and stops a Ray started here) when this executor started or joined Ray.

    Parameters
    ----------
    address : str, optional
        A cluster's address, "auto" for the one Ray finds (RAY_ADDRESS, else the latest
        `ray start` here); None: start a local Ray.
    num_cpus : int, optional
        The CPUs of a local Ray.
    node_ip_address : str, optional
        The address this driver gives the cluster.
    ship : {"code", "installed"}
        How the nodes get howwhy.
    retries : int
        How often a unit that raises is rerun.
    connect_timeout : float
        Seconds a cluster address has to answer, a positive number.

    Raises
    ------
    RuntimeError
        When Ray is not installed, or the cluster cannot be reached or joined (one line).
    ValueError
        When ``ship`` or ``connect_timeout`` is invalid.
    """

    kind = "ray"

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = None,
        node_ip_address: str | None = None,
        ship: str = "code",
        retries: int = 1,
        connect_timeout: float = CONNECT_TIMEOUT,
    ):
        try:  # ray: 0.24 s, and optional; every study (so each local worker) imports this module
            import ray
        except ImportError as error:
            raise RuntimeError(
                "the ray executor needs Ray: pip install 'howwhy[distributed]'"
            ) from error
        if ship not in SHIP_CHOICES:
            raise ValueError(f"ship: {ship!r} is not one of {', '.join(SHIP_CHOICES)}")
        if not (math.isfinite(connect_timeout) and connect_timeout > 0):
            raise ValueError(f"connect_timeout: {connect_timeout!r} is not a positive number")
        self._ray = ray
        self.address = address
        self.ship = ship
        self.retries = retries
        self._staging: tempfile.TemporaryDirectory | None = None
        self._runtime_env: dict | None = None
        self._connected = False
        if ray.is_initialized():
            return
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            target = _find_cluster(ray) if address == "auto" else address
            check_reachable(target, connect_timeout)
            node_ip_address = node_ip_address or driver_node_ip(target)
            options["address"] = target
        else:
            # a new Ray, never one found through RAY_ADDRESS or a `ray start` here, that
            # registers and listens on loopback only
            node_ip_address = LOOPBACK
            options |= {"address": "local", "num_cpus": num_cpus}
        if node_ip_address:
            options["_node_ip_address"] = node_ip_address
        if ship == "code":
            # py_modules from a local folder are uploaded at the job level only
            options["runtime_env"] = self.runtime_env()
        with contextlib.ExitStack() as stack:
            if _is_loopback(node_ip_address):
                stack.enter_context(_loopback_as_given(ray))
            if not address:
                ray.init(**options)
            else:
                stack.enter_context(_one_connect_attempt())
                try:
                    ray.init(**options)
                except (ConnectionError, RuntimeError) as error:
                    lines = str(error).strip().splitlines() or [type(error).__name__]
                    raise RuntimeError(
                        f"Ray address {target}: it answers, but this driver could not join the "
                        f"cluster ({lines[0]}); where its nodes advertise another address, give "
                        f"that one, or set {NODE_IP_VARIABLE} to this machine's address as they "
                        "see it"
                    ) from None
        self._connected = True

    def runtime_env(self) -> dict | None:
        """Return the job's ``runtime_env``, staging the packages on the first call.

        Given to ``ray.init`` when this executor connects; a driver that connected Ray itself
        passes it (or its own) there, since Ray uploads local folders at the job level only.

        Returns
        -------
        dict or None
            ``{"py_modules": [staged folder]}``, or None when the nodes have howwhy
            (``ship="installed"``).
        """
        if self.ship == "installed":
            return None
        if self._runtime_env is None:
            self._staging = tempfile.TemporaryDirectory(prefix="howwhy-ray-")
            staged = stage_project(Path(self._staging.name))
            self._runtime_env = {"py_modules": [str(staged)]}
        return self._runtime_env

    def run(self, fn, arguments):
        """Run the units as Ray tasks (see ``Executor.run``).

        Parameters
        ----------
        fn : callable
            The unit function.
        arguments : iterable of tuple
            One argument tuple per unit.

        Yields
        ------
        tuple of (int, Any)
            ``(index, result)`` as each unit finishes.

        Raises
        ------
        UnitsFailed
            When units still fail after their retries.
        """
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
        """Disconnect from Ray (stopping a Ray started here) and remove the staged packages."""
        if self._connected:
            self._ray.shutdown()
            self._connected = False
        if self._staging is not None:
            self._staging.cleanup()
            self._staging = None

    def describe(self):
        """Return ``kind``, ``address``, ``ship`` and ``retries``, for config.json."""
        return {
            "kind": self.kind,
            "address": self.address,
            "ship": self.ship,
            "retries": self.retries,
        }


def _is_loopback(host: str | None) -> bool:
    return host is not None and (host == "localhost" or host.startswith("127.") or host == "::1")


def _host_port(address: str) -> tuple[str, int] | None:
    """Split ``host:port`` (``[::1]:port``, or a Ray Client ``ray://host:port``).

    None for an address Ray resolves itself ("auto").
    """
    host, colon, port = address.removeprefix("ray://").rpartition(":")
    if not colon or not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def _find_cluster(ray) -> str:
    """Find the cluster address "auto" stands for, as Ray would.

    RAY_ADDRESS, else the latest `ray start` on this machine; found here so that it is
    checked and dialled like one given.
    """
    try:
        return ray._private.services.get_ray_address_from_environment("auto", None)
    except ConnectionError as error:
        raise RuntimeError(f"Ray address auto: {error}") from None


def driver_node_ip(address: str) -> str | None:
    """Return the address a driver names itself to the cluster at ``address`` by default.

    Parameters
    ----------
    address : str
        The cluster's address.

    Returns
    -------
    str or None
        127.0.0.1 for a loopback address (whose nodes listen on loopback); None (Ray's own
        choice) for other addresses and for Ray Client (``ray://``) ones.
    """
    parts = _host_port(address)
    if address.startswith("ray://") or parts is None or not _is_loopback(parts[0]):
        return None
    return LOOPBACK


def check_reachable(address: str, timeout: float) -> None:
    """Refuse a cluster address that does not answer as a gRPC server within ``timeout``.

    Ray itself retries a dead address for many minutes without a word. "auto" is left to Ray;
    with TLS (RAY_USE_TLS) only the port is tried.

    Parameters
    ----------
    address : str
        The cluster's address.
    timeout : float
        Seconds it has to answer.

    Raises
    ------
    RuntimeError
        In one line, when the address cannot be reached, does not answer in time, or does
        not answer as a Ray cluster.
    """
    parts = _host_port(address)
    if parts is None:
        return
    deadline = time.monotonic() + timeout
    wait = f"no answer within {timeout:g} s (set {CONNECT_TIMEOUT_VARIABLE} to wait longer)"
    try:
        with socket.create_connection(parts, timeout=timeout) as connection:
            if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
                return
            connection.settimeout(max(deadline - time.monotonic(), 0.001))
            connection.sendall(HTTP2_GREETING)
            header = connection.recv(9)
    except TimeoutError:
        raise RuntimeError(f"Ray address {address}: {wait}") from None
    except OSError as error:
        reason = error.strerror or str(error)
        raise RuntimeError(
            f"Ray address {address}: cannot be reached ({reason}); is Ray running there?"
        ) from None
    if len(header) < 4 or header[3] != SETTINGS_FRAME:
        raise RuntimeError(
            f"Ray address {address}: the port answers, but not as a Ray cluster (no gRPC greeting)"
        )


@contextlib.contextmanager
def _loopback_as_given(ray):
    """Let ``ray.init`` use 127.0.0.1 / localhost as given, for this node and the cluster alike.

    Ray rewrites a loopback node or bootstrap address to this machine's outward address
    (``ray._private.services.resolve_ip_for_localhost``, also behind `ray start
    --node-ip-address`): a Ray started here would register and listen there, and a driver
    would dial a loopback cluster where it does not listen, retrying for good. The rewrite
    is switched off while ``ray.init`` runs.
    """
    services = ray._private.services
    original = services.resolve_ip_for_localhost
    services.resolve_ip_for_localhost = lambda host: host
    try:
        yield
    finally:
        services.resolve_ip_for_localhost = original


@contextlib.contextmanager
def _one_connect_attempt():
    """Allow one GCS connect attempt (Ray's ``RAY_gcs_server_port_wait_time_s``, unless set).

    For an address that has just answered, so that a failure surfaces after one of Ray's
    30 s connect windows instead of twenty.
    """
    variable = "RAY_gcs_server_port_wait_time_s"
    if variable in os.environ:
        yield
        return
    os.environ[variable] = "1"
    try:
        yield
    finally:
        del os.environ[variable]


def connect_timeout_from_environment() -> float:
    """Read HOWWHY_RAY_CONNECT_TIMEOUT in seconds (default 30), a positive finite number.

    Returns
    -------
    float
        The timeout.

    Raises
    ------
    ValueError
        Naming the variable, when its value is not a positive number.
    """
    text = os.environ.get(CONNECT_TIMEOUT_VARIABLE)
    if text is None:
        return CONNECT_TIMEOUT
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{CONNECT_TIMEOUT_VARIABLE}={text!r}: give a positive number of seconds")
    return value


def make_executor(kind: str = "local", workers: int | None = None, address: str | None = None):
    """Make the executor named by `--executor`, `--workers` and `--address`.

    For Ray, the driver's node address, the shipping mode and the connect timeout come from
    HOWWHY_RAY_NODE_IP, HOWWHY_RAY_SHIP and HOWWHY_RAY_CONNECT_TIMEOUT.

    Parameters
    ----------
    kind : {"local", "ray"}
        The executor.
    workers : int, optional
        Worker processes (local) or CPUs of a local Ray.
    address : str, optional
        A Ray cluster's address.

    Returns
    -------
    Executor
        The executor.

    Raises
    ------
    ValueError
        When ``kind`` or an environment variable is invalid.
    RuntimeError
        As ``RayExecutor`` raises it.
    """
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
            connect_timeout=connect_timeout_from_environment(),
        )
    raise ValueError(f"unknown executor {kind!r} (choose from {', '.join(EXECUTOR_KINDS)})")

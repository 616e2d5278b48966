"""Where sweep tasks run: in this process, on a local process pool, or on a Dask cluster.

An executor maps a picklable top-level function over tasks and yields results as they
finish, in any order. Results never depend on the executor: every task carries its own
seed key, so the caller sorts them by key before aggregating.

Every process that runs tasks pins its BLAS pools to one thread first (bench.common.threads:
small matrices, several processes on shared cores), unless the usual environment
variables say otherwise: this one for the serial and the local executor, each pool
worker in its initialiser, each Dask worker through a worker plugin.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar, cast

from bench.common.threads import pin_threads
from calib.errors import InputError

T = TypeVar("T")
R = TypeVar("R")
_NONE = object()  # the end of a task iterator


class Executor(Protocol):
    """Runs `fn` on each task, yielding results as they complete (any order)."""

    name: str
    workers: int

    def map_unordered(self, fn: Callable[[T], R], tasks: Iterable[T]) -> Iterator[R]: ...

    def close(self) -> None: ...


def max_workers() -> int:
    """The largest local pool: 4 processes per core (beyond, they only share the cores and
    the memory, which a typo such as 1000000 would exhaust)."""
    return 4 * (os.cpu_count() or 1)


class SerialExecutor:
    """In this process, one task after another."""

    name = "serial"
    workers = 1

    def map_unordered(self, fn: Callable[[T], R], tasks: Iterable[T]) -> Iterator[R]:
        pin_threads()
        for task in tasks:
            yield fn(task)

    def close(self) -> None:
        """Nothing to release."""


def start_method() -> str:
    """How the local pool starts its workers: "fork" on Linux when this process runs no
    other Python thread, else "spawn" (a fresh interpreter).

    A forked worker starts with this process's modules imported; a spawned one imports
    numpy, scipy, mujoco and calib again, 0.95 s of CPU that on 2 cores held the sweep's
    parallel efficiency at 320 trials below 0.8. Forking is safe here: the worker only
    computes (no other thread's lock is needed in it), OpenBLAS re-creates its pool after
    a fork, and the only threads left at that point are OpenBLAS's own. A Dask client, a
    recording stream or a caller's threads make it spawn. Elsewhere (macOS: system
    libraries that do not survive a fork) it spawns.
    """
    if sys.platform.startswith("linux") and threading.active_count() == 1:
        return "fork"
    return "spawn"


# prctl(2) option: the signal the kernel sends this process when its parent dies.
_PR_SET_PDEATHSIG = 1


def start_worker(parent: int) -> None:
    """A local pool worker's initialiser: end with the parent `parent` (pid), then pin
    the BLAS pools.

    A pool's workers wait on a pipe whose write end they inherited themselves, so a
    parent killed by SIGKILL (no atexit, no shutdown) never closes it: they would finish
    their tasks and linger. On Linux the kernel kills them with the parent
    (PR_SET_PDEATHSIG); elsewhere a daemon thread watches the parent's pid.
    """
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    else:
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    if os.getppid() != parent:  # the parent died before the death signal was armed
        os._exit(1)
    pin_threads()


def _watch_parent(parent: int) -> None:
    """Exit this worker once its parent is gone (reparented: another parent pid)."""
    import time

    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)


class LocalExecutor:
    """`workers` processes on this machine (default: all local cores): this one and
    `workers - 1` started when the executor is built (start_method).

    This process computes tasks too, between handing results back, so it does not idle
    while a worker starts or while the others compute, and one process fewer starts.
    Each worker pins its BLAS pools to one thread in its initialiser (and this process
    in map_unordered, as SerialExecutor does): spinning BLAS threads of several processes
    on shared cores made the pool ten times slower than serial. At most 4 tasks per
    worker are in flight, so an interruption loses little work.
    """

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        count = (os.cpu_count() or 1) if workers is None else workers
        if count < 1:
            raise InputError(f"workers: must be >= 1, got {workers!r}")
        self.workers = count
        self._pool: ProcessPoolExecutor | None = None
        if count > 1:
            self._pool = ProcessPoolExecutor(
                max_workers=count - 1,
                mp_context=multiprocessing.get_context(start_method()),
                initializer=start_worker,
                initargs=(os.getpid(),),
            )
            # Start them now, while no thread of the pool's own runs yet: a spawning pool
            # starts a process per submitted task, a forking one all at the first.
            for _ in range(count - 1):
                self._pool.submit(int)

    def map_unordered(self, fn: Callable[[T], R], tasks: Iterable[T]) -> Iterator[R]:
        pin_threads()
        pending: set[Future[R]] = set()
        queue = iter(tasks)
        # Enough queued that a worker never waits for this process to finish its task.
        window = 4 * (self.workers - 1)
        while True:
            # This process takes the next task before the pool is topped up, so a single
            # task (one scene) never waits for a worker to start.
            mine = next(queue, _NONE)
            while self._pool is not None and len(pending) < window:
                task = next(queue, _NONE)
                if task is _NONE:
                    break
                pending.add(self._pool.submit(fn, cast(T, task)))
            if mine is not _NONE:
                yield fn(cast(T, mine))
            elif not pending:
                return
            else:
                wait(pending, return_when=FIRST_COMPLETED)
            done = {f for f in pending if f.done()}
            pending -= done
            for future in done:
                yield future.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """Tasks on a Dask distributed cluster (`distributed.Client(address)`).

    Workers must import this project (same code on their path). Pass `client` to reuse an
    existing client (tests with a LocalCluster); otherwise one is opened on `address`.
    """

    name = "dask"

    def __init__(self, address: str | None = None, client: Any = None) -> None:
        try:
            import distributed
        except ImportError:
            raise InputError(
                "dask: the 'distributed' package is not installed (pip install hexbench[cluster])"
            ) from None
        if client is None:
            if not address:
                raise InputError("dask: give the scheduler address, e.g. tcp://host:8786")
            try:
                client = distributed.Client(address, timeout=30)  # type: ignore[no-untyped-call]
            except (OSError, TimeoutError) as exc:
                raise InputError(f"dask: cannot connect to {address} ({exc})") from None
            self._owned = True
        else:
            self._owned = False
        self._client = client
        from bench.sweep.dask_plugin import PLUGIN_NAME, PinThreadsPlugin

        # Workers that join later run it too; registering again under the name replaces it.
        client.register_plugin(PinThreadsPlugin(), name=PLUGIN_NAME)
        self._as_completed = distributed.as_completed
        self.workers = max(1, len(client.scheduler_info().get("workers", {})))

    def map_unordered(self, fn: Callable[[T], R], tasks: Iterable[T]) -> Iterator[R]:
        futures = [self._client.submit(fn, task, pure=False) for task in tasks]
        for future in self._as_completed(futures):  # type: ignore[no-untyped-call]
            yield future.result()

    def close(self) -> None:
        if self._owned:
            self._client.close()


@dataclass(frozen=True)
class ExecutorSpec:
    """Which executor to build.

    Attributes:
        kind: "serial", "local" or "dask".
        workers: local pool size (None: all cores); ignored otherwise.
        address: Dask scheduler address (kind "dask").
    """

    kind: str = "local"
    workers: int | None = None
    address: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("serial", "local", "dask"):
            raise InputError(f"--executor: expected serial, local or dask, got {self.kind!r}")
        if self.workers is not None and self.workers < 1:
            raise InputError(f"--workers: must be >= 1, got {self.workers!r}")
        if self.workers is not None and self.workers > max_workers():
            raise InputError(
                f"--workers: at most {max_workers()} (4 per core of this machine), got "
                f"{self.workers}: each is a process with its own MuJoCo model"
            )
        if self.kind == "dask" and not self.address:
            raise InputError(
                "--executor dask: needs the scheduler address; give it with --dask ADDRESS"
            )

    def build(self) -> Executor:
        """A ready executor (close it when done)."""
        if self.kind == "serial" or (self.kind == "local" and self.workers == 1):
            return SerialExecutor()
        if self.kind == "local":
            return LocalExecutor(self.workers)
        return DaskExecutor(self.address)

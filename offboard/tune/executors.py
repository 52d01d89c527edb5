"""Where tasks run: in this process, on a pool of local processes, or on a Ray cluster.

Every executor maps a module-level function over a list of picklable tasks and returns the
results in task order, calling ``on_done`` once per finished task (for progress bars). Results do
not depend on the executor: tasks carry their own seeds.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import signal
from collections.abc import Callable, Sequence
from typing import Any, Protocol, TypeVar

from offboard.children import process_pool

T = TypeVar("T")
R = TypeVar("R")
DoneFn = Callable[[int], None]

# one BLAS/OpenCV thread per worker: the pool provides the parallelism
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def local_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class Executor(Protocol):
    workers: int

    def map(self, fn: Callable[[T], R], tasks: Sequence[T],
            on_done: DoneFn | None = None) -> list[R]: ...

    def close(self) -> None: ...


class SerialExecutor:
    """In this process, one task after the other."""

    workers = 1

    def map(self, fn: Callable[[T], R], tasks: Sequence[T],
            on_done: DoneFn | None = None) -> list[R]:
        out = []
        for i, t in enumerate(tasks):
            out.append(fn(t))
            if on_done is not None:
                on_done(i)
        return out

    def close(self) -> None:
        return None

    def describe(self) -> str:
        return "serial (this process)"


def _init_worker() -> None:
    # Ctrl-C reaches the whole process group: the parent handles it, workers finish their task
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import cv2

        cv2.setNumThreads(1)
    except ImportError:  # pragma: no cover - OpenCV is a dependency
        pass


class ProcessExecutor:
    """A persistent pool of ``workers`` spawned processes (spawn: no forked threads)."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"workers: must be >= 1, got {workers}")
        self.workers = workers
        for name in _THREAD_VARS:
            os.environ.setdefault(name, "1")
        self._pool = process_pool(workers, initializer=_init_worker)

    def map(self, fn: Callable[[T], R], tasks: Sequence[T],
            on_done: DoneFn | None = None) -> list[R]:
        futures = {self._pool.submit(fn, t): i for i, t in enumerate(tasks)}
        out: list[Any] = [None] * len(tasks)
        try:
            for fut in cf.as_completed(futures):
                i = futures[fut]
                out[i] = fut.result()
                if on_done is not None:
                    on_done(i)
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
        return out

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def describe(self) -> str:
        return f"process pool ({self.workers} workers)"


class RayExecutor:
    """Tasks as Ray remote calls. ``address``: "auto" (a running cluster found by Ray),
    "local" (start a single-node cluster owned by this process), or a cluster address
    (``host:port`` or ``ray://host:port``). When this process is already connected to Ray,
    that connection is used as it is."""

    def __init__(self, address: str = "auto", num_cpus: int | None = None) -> None:
        try:
            import ray
        except ImportError as exc:
            raise RuntimeError(
                "--ray needs the optional extra: pip install 'offboard[ray]'"
            ) from exc
        self._ray = ray
        self._owned = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                      "configure_logging": False}
            if address == "local":
                ray.init(num_cpus=num_cpus or local_cores(), **kwargs)
            else:
                ray.init(address=address, **kwargs)
            self._owned = True
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remotes: dict[Callable[..., Any], Any] = {}

    def map(self, fn: Callable[[T], R], tasks: Sequence[T],
            on_done: DoneFn | None = None) -> list[R]:
        ray = self._ray
        remote = self._remotes.get(fn)
        if remote is None:
            remote = ray.remote(num_cpus=1)(fn)
            self._remotes[fn] = remote
        refs = [remote.remote(t) for t in tasks]
        index = {r.hex(): i for i, r in enumerate(refs)}
        out: list[Any] = [None] * len(tasks)
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    i = index[ref.hex()]
                    out[i] = ray.get(ref)
                    if on_done is not None:
                        on_done(i)
        except BaseException:
            for ref in pending:
                ray.cancel(ref)
            raise
        return out

    def close(self) -> None:
        if self._owned:
            self._ray.shutdown()
            self._owned = False

    def describe(self) -> str:
        return f"ray ({self.workers} CPUs)"


def make_executor(workers: int | None = None, ray_address: str | None = None) -> Any:
    """Ray when ``ray_address`` is given; else a process pool of ``workers`` (default: the
    local cores), or this process alone for one worker."""
    if ray_address:
        return RayExecutor(ray_address, num_cpus=workers)
    n = local_cores() if workers is None else workers
    if n < 1:
        raise ValueError(f"--workers: must be >= 1, got {n}")
    return SerialExecutor() if n == 1 else ProcessExecutor(n)


__all__ = [
    "Executor",
    "ProcessExecutor",
    "RayExecutor",
    "SerialExecutor",
    "local_cores",
    "make_executor",
]

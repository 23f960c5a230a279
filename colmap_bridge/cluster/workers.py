"""Where the frames run: a LocalCluster sized to this machine, or the workers of a scheduler elsewhere.

A Dask worker here runs one frame at a time (one task slot); the frame's own kernels (numba, OpenMP,
BLAS, OpenCV) get ``threads_per_worker`` threads, so workers x threads stays within the cores instead
of every worker starting one thread per core.
"""
from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass

from ..errors import BridgeError

# the thread pools a frame's libraries size from the environment when they load
THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
CONNECT_TIMEOUT_S = 30
WORKER_WAIT_S = 120


def usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class LocalPlan:
    workers: int
    threads_per_worker: int
    cores: int

    def describe(self) -> str:
        return (f"LocalCluster: {self.workers} worker(s) x {self.threads_per_worker} thread(s) on "
                f"{self.cores} core(s), one frame at a time per worker")


def plan_local(frames: int, workers: int | None = None, threads: int | None = None, cores: int | None = None) -> LocalPlan:
    """Workers x threads within the cores: by default one worker per frame up to the core count, the
    cores shared out among them (a short sequence gets fewer, wider workers)."""
    cores = cores or usable_cores()
    if workers is None and threads is None:
        workers = max(1, min(frames, cores))
    if workers is None:
        workers = max(1, min(frames, cores // threads))
    if threads is None:
        threads = max(1, cores // workers)
    return LocalPlan(workers, threads, cores)


def thread_environment(threads: int) -> dict[str, str]:
    return {name: str(threads) for name in THREAD_VARIABLES}


def set_threads(threads: int) -> None:
    """Inside a running worker (whose pools already exist): limit numba's and OpenCV's threads."""
    import cv2
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    cv2.setNumThreads(threads)


@dataclass
class Connection:
    client: object  # distributed.Client
    scheduler: str
    dashboard: str | None
    plan: LocalPlan | None  # None when the workers were started elsewhere


@contextlib.contextmanager
def connect(*, scheduler: str | None, frames: int, workers: int | None, threads: int | None,
            retries: int) -> Iterator[Connection]:
    """A Client: to ``scheduler``, or to a LocalCluster started (and closed afterwards) here."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError) as e:
            raise BridgeError(f"cannot reach the Dask scheduler ({type(e).__name__}: {e})", field="scheduler") from None
        try:
            try:
                client.wait_for_workers(1, timeout=WORKER_WAIT_S)
            except TimeoutError:
                raise BridgeError(f"no worker joined the scheduler within {WORKER_WAIT_S} s (start some with "
                                  f"`dask worker {scheduler} --nthreads 1`)", field="scheduler") from None
            yield Connection(client, scheduler, _dashboard(client), None)
        finally:
            client.close()
        return

    plan = plan_local(frames, workers, threads)
    # the workers' own logs would repeat, between the progress bar's lines, what the failure records say
    # a frame whose worker dies is run elsewhere this many times before it counts as failed
    with dask.config.set({"distributed.scheduler.allowed-failures": retries}):
        cluster = LocalCluster(n_workers=plan.workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.CRITICAL,
                               env=thread_environment(plan.threads_per_worker))
    try:
        client = Client(cluster)
        try:
            yield Connection(client, cluster.scheduler_address, _dashboard(client), plan)
        finally:
            client.close()
    finally:
        cluster.close()


def _has_dashboard() -> bool:
    return importlib.util.find_spec("bokeh") is not None  # the dashboard needs bokeh (optional)


def _dashboard(client) -> str | None:
    """The dashboard's address, when the scheduler serves one (it lists the port even when it cannot)."""
    if "dashboard" not in client.scheduler_info().get("services", {}):
        return None
    return client.dashboard_link if client.run_on_scheduler(_has_dashboard) else None

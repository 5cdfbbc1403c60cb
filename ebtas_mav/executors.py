"""Where independent work runs — the legs of one plan (``ebtas plan --dask``), the cells of a sweep (``ebtas
sweep --dask``): a local process pool, this process, or a Dask ``distributed`` cluster.  All three are a
:class:`concurrent.futures.Executor` (or ``None`` for in-process), so the callers have one code path.

Workers run with one BLAS thread (:func:`init_worker`): the pool through its initializer, the
Dask workers present at connection through ``client.run``.  Workers that join a Dask cluster later are not
reached; start them with ``OMP_NUM_THREADS=1`` (a ``LocalCluster`` with ``threads_per_worker=1``).
"""
from __future__ import annotations

import os
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from typing import Iterator

from .errors import ScenarioError


def init_worker() -> None:
    """Worker processes: one BLAS thread each, or two workers oversubscribe two cores (SOLVERS.md); and the leg
    solver loaded (Dask workers at connection, spawned workers at start; forked ones usually have it already)."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except Exception:  # threadpoolctl is optional
        pass
    from .trajectory import sca  # noqa: F401


@contextmanager
def open_executor(workers: int | None = None, dask_address: str | None = None,
                  connect_timeout_s: float | None = None) -> Iterator[Executor | None]:
    """The executor to run on: a Dask cluster's (``dask_address``, e.g. ``tcp://127.0.0.1:8786``), a local
    process pool of ``workers`` (default: the CPU count), or ``None`` (in this process) for 1 worker.

    ``connect_timeout_s``: how long to try to reach the scheduler (default: ``distributed.comm.timeouts.connect``,
    30 s unless configured, e.g. by ``DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=5s``).
    An address that is malformed or where no scheduler answers raises :class:`ScenarioError` naming it.  The
    pool is shut down and the client closed on exit."""
    if dask_address is not None:
        with dask_client(dask_address, connect_timeout_s) as client:
            yield client.get_executor(pure=False)
        return
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ScenarioError(f"--workers must be >= 1, got {n}")
    if n == 1:
        yield None
        return
    pool = process_pool(n)
    try:
        yield pool
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def process_pool(n: int) -> ProcessPoolExecutor:
    """A pool of ``n`` worker processes, each set up by :func:`init_worker` (one BLAS thread,
    the leg solver loaded).  The workers are forked at once (a no-op job launches them all, as the first job of a
    fork pool does), before this process starts threads of its own (the flight model's warm-up)."""
    pool = ProcessPoolExecutor(max_workers=n, initializer=init_worker)
    pool.submit(os.getpid)
    return pool


@contextmanager
def dask_client(address: str, connect_timeout_s: float | None = None):
    """A ``distributed.Client`` connected to the scheduler at ``address`` whose workers run one BLAS thread;
    one-line :class:`ScenarioError` if dask is missing, the address is malformed or nobody answers."""
    try:
        from distributed import Client
    except ImportError:
        raise ScenarioError("--dask needs the dask distributed package (pip install \"dask[distributed]\")") \
            from None
    kwargs = {} if connect_timeout_s is None else {"timeout": connect_timeout_s}
    try:
        client = Client(address, **kwargs)
    except ValueError as exc:  # no port, unknown scheme, ...
        raise ScenarioError(f"--dask {address}: not a scheduler address: {exc}") from None
    except (OSError, TimeoutError) as exc:
        raise ScenarioError(f"--dask {address}: cannot connect to the scheduler: {exc}") from None
    try:
        try:
            client.run(init_worker)
        except Exception as exc:  # e.g. ebtas_mav not importable on a worker
            raise ScenarioError(f"--dask {address}: the workers cannot run ebtas_mav ({type(exc).__name__}: "
                                f"{exc}); install it on every worker") from None
        yield client
    finally:
        client.close()


"""Run independent flights in parallel: local processes or a Ray cluster, the same results either way.

A job is a picklable description and ``fn(job)`` a pure function of it that
builds its own plant and controller and returns its metrics; so nothing depends
on which worker runs it or when, and :func:`run_jobs` returns the results in the
order of the jobs whatever the backend:

* ``"local"``: a ``concurrent.futures`` pool of ``workers`` processes (forked
  from a fork server that imported the job's module, one BLAS thread each);
  ``workers=1`` runs the jobs in this process, one after the other (nothing is
  pickled);
* ``"ray"``: Ray core tasks (one CPU each) on the cluster at ``address``, or on a
  local Ray started here (``ray.init()``) and stopped after. Ray is the optional
  extra ``dkmpc[ray]``; a cluster's nodes need dkmpc installed too.

Step times measured by jobs running side by side compete for the cores: compare
them only between runs made with the same number of workers.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

from dkmpc.errors import ConfigError, DkmpcError
from dkmpc.progress import progress_bar
from dkmpc.workers import die_with, reap_descendants

#: The backends :func:`run_jobs` knows.
BACKENDS = ("local", "ray")

J = TypeVar("J")
R = TypeVar("R")


def default_workers() -> int:
    """The machine's CPU count (at least 1)."""
    return max(1, os.cpu_count() or 1)


def _one_thread() -> None:
    """One BLAS thread (small matrices; the workers share the cores)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def _worker_start(command_pid: int) -> None:
    """A local worker's start: one BLAS thread, and an end of its own when the command is killed."""
    _one_thread()
    die_with(command_pid)


def _call(fn: Callable[[Any], Any], job: Any) -> Any:
    _one_thread()
    return fn(job)


def run_jobs(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = False,
    desc: str = "flights",
    unit: str = "flight",
) -> list[R]:
    """``[fn(job) for job in jobs]``, run on ``backend``.

    Args:
        fn: a pure function of its job (module level, so that it pickles).
        jobs: the jobs (picklable for ``workers > 1`` or Ray).
        backend: ``"local"`` or ``"ray"``.
        workers: local processes (default :func:`default_workers`), or the CPUs of a local Ray.
        address: the Ray cluster to join (``"auto"``, ``"ray://host:10001"``, ...); ``None``: a local Ray.
        progress: report finished jobs on stderr.
        desc: what the progress line counts; unit: one job, in the progress line's words.

    Returns:
        The results, in the order of ``jobs``.

    Raises:
        ConfigError: an unknown backend, workers < 1, or an address without Ray.
        DkmpcError: Ray is asked for but not installed.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; expected one of {list(BACKENDS)}")
    if workers is not None and workers < 1:
        raise ConfigError(f"workers = {workers}; expected >= 1")
    if address is not None and backend != "ray":
        raise ConfigError(f"a cluster address ({address}) needs backend 'ray'; found {backend!r}")
    jobs = list(jobs)
    n_workers = workers or default_workers()
    bar = progress_bar(len(jobs), desc, unit=unit, enabled=progress, leave=False)
    try:
        if backend == "ray":
            return _run_ray(fn, jobs, n_workers if workers else None, address, bar)
        if n_workers == 1 or len(jobs) <= 1:
            out = []
            for job in jobs:
                out.append(fn(job))
                bar.update(1)
            return out
        results: list[Any] = [None] * len(jobs)
        # a fork server imports the job's module once; the workers fork from it (fresh of this process's threads)
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload([fn.__module__])
        start = {"initializer": _worker_start, "initargs": (os.getpid(),)}
        with ProcessPoolExecutor(min(n_workers, len(jobs)), mp_context=ctx, **start) as pool:
            futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                bar.update(1)
        return results
    finally:
        bar.close()


def _run_ray(fn: Callable[[Any], Any], jobs: list[Any], cpus: int | None, address: str | None, bar) -> list[Any]:
    try:
        import ray
    except ImportError:
        raise DkmpcError("--backend ray needs Ray: pip install 'dkmpc[ray]'") from None
    started = False
    if not ray.is_initialized():
        if address is None:
            ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False, configure_logging=False)
            reap_descendants()  # a killed command would leave the local Ray's agents running
        else:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        started = True
    try:
        task = ray.remote(num_cpus=1)(_call)
        refs = [task.remote(fn, job) for job in jobs]
        index = {r: i for i, r in enumerate(refs)}
        results: list[Any] = [None] * len(jobs)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for r in done:
                results[index[r]] = ray.get(r)
                bar.update(1)
        return results
    finally:
        if started:
            ray.shutdown()

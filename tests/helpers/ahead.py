"""Long runs of a test module, started ahead in worker processes so that they overlap: the suite
is one process, and through an in-process mission or drive a second core idles (a mission on
Ray keeps two busy: its runs overlap only where there are more cores, RAY_RUN_CORES).

A test marks what it asserts on with ``@takes(lambda **params: [key, ...])`` (its parameters
give the keys) and reads a run's result with ``runs.result(key)``; a run that raised raises
in every test that takes it. Only the runs of the tests pytest selected start (``-k`` runs
one). With one worker (fewer cores than two runs keep busy, or ``FSACTORS_TEST_JOBS=1``) each run
happens in this process when a test first asks for it, as before."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
from collections.abc import Callable, Iterable
from typing import Any

Job = tuple[Callable[..., Any], tuple]


def takes(keys: Callable[..., Iterable[str]]):
    """Declare the runs a test asserts on, as a function of its parameters."""
    def mark(fn):
        fn.takes = keys
        return fn
    return mark


def wanted(request) -> list[str]:
    """The keys of the runs that the selected tests of ``request``'s module take, in the
    order of those tests."""
    keys: list[str] = []
    for item in request.session.items:
        fn = getattr(item, "function", None)
        if getattr(item, "module", None) is not request.module or not hasattr(fn, "takes"):
            continue
        params = item.callspec.params if hasattr(item, "callspec") else {}
        keys += [k for k in fn.takes(**params) if k not in keys]
    return keys


MAX_WORKERS = 4  # a mission on Ray holds ~1.3 GB (driver and host processes)


def workers(n_jobs: int, cores_per_run: int = 1) -> int:
    """Worker processes for ``n_jobs`` runs that each keep ``cores_per_run`` cores busy:
    ``FSACTORS_TEST_JOBS``, else the cores' share (at most MAX_WORKERS), never more than the
    runs."""
    share = (os.cpu_count() or 1) // cores_per_run
    n = int(os.environ.get("FSACTORS_TEST_JOBS") or min(share, MAX_WORKERS))
    return max(1, min(n, n_jobs))


class Runs:
    """``jobs``: key -> (picklable function, its arguments); those under ``keys`` start now.
    ``initializer(*initargs)`` prepares each worker process (e.g. joins the session's Ray);
    ``cores_per_run``: what one run keeps busy (see :func:`workers`)."""

    def __init__(self, jobs: dict[str, Job], keys: list[str],
                 initializer: Callable[..., None] | None = None, initargs: tuple = (),
                 cores_per_run: int = 1):
        self._jobs = jobs
        self._done: dict[str, cf.Future] = {}
        n = workers(len(keys), cores_per_run)
        self._pool = None if n == 1 else cf.ProcessPoolExecutor(
            n, mp_context=mp.get_context("spawn"), initializer=initializer, initargs=initargs)
        if self._pool is not None:
            for key in keys:
                fn, args = jobs[key]
                self._done[key] = self._pool.submit(fn, *args)

    def result(self, key: str) -> Any:
        if key not in self._done:  # one worker, or a key no selected test declared
            fut: cf.Future = cf.Future()
            fn, args = self._jobs[key]
            try:
                fut.set_result(fn(*args))
            except Exception as e:  # noqa: BLE001 - raised again in each test that takes it
                fut.set_exception(e)
            self._done[key] = fut
        return self._done[key].result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


# a lockstep mission on Ray keeps two cores busy (its driver and its hosts work on pipelined
# steps): two side by side gain nothing on a 2-core machine
RAY_RUN_CORES = 2


def join_ray(address: str) -> None:
    """Worker initializer: join the Ray cluster at ``address`` (the session's), and leave it
    when the worker exits (pool workers exit through multiprocessing's finalizers, not atexit)."""
    from multiprocessing.util import Finalize

    import ray

    from fsactors.runtime.ray_host import init_ray

    init_ray(address=address)
    Finalize(None, ray.shutdown, exitpriority=10)

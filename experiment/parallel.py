"""Independent units of work (pilot participants, simulated studies, replay grid points) on Dask.

One way to run N independent, deterministic units: :func:`iter_units` (results as they finish), collected in input
order by :func:`run_units`, wrapped as a map function by :func:`mapper`. ``--jobs 1`` (the default) calls them one
after the other in this process; ``--jobs N`` starts an embedded :class:`distributed.LocalCluster` on this machine
(N worker *processes*, one thread each, every port on 127.0.0.1 and random, no dashboard) for the duration of the call;
``--scheduler ADDRESS`` submits to an existing Dask scheduler instead (a lab cluster, dask-jobqueue on SLURM), so
scaling out needs no code change. Every unit's random streams derive from its own (seed, participant, condition)
tags, never from where or when it runs, so the results are the same in all three modes. A tqdm bar over
``as_completed`` shows progress on a terminal; in a pipe or a log one plain line per unit (if the caller gives
``line``).

Writers never race: a unit either returns its result for the caller (one writer, in this process) or writes only
files that no other unit writes (a pilot participant's own session folder); shared files (dataset.json,
participants.tsv, tables) are written by the caller. Workers of an external scheduler must see the same file
system and import this package (same version), as the units name files and functions, not data.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from experiment.errors import UserError

MAX_JOBS = 256


def add_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    """``--jobs N`` and ``--scheduler ADDRESS`` (``what`` names the units in the help text)."""
    parser.add_argument(
        "--jobs",
        type=int,
        default=1,
        metavar="N",
        help=f"run the {what} on N Dask worker processes of this machine (default 1: serially, in this process)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="submit to an existing Dask scheduler (e.g. tcp://10.0.0.5:8786) instead of a local cluster",
    )


def check_jobs(jobs: int, scheduler: str | None) -> None:
    """UserError for a bad ``--jobs`` / ``--scheduler``."""
    if not 1 <= jobs <= MAX_JOBS:
        raise UserError(f"--jobs: must be 1..{MAX_JOBS}, got {jobs}")
    if scheduler is not None and not scheduler.strip():
        raise UserError("--scheduler: empty address")


@contextlib.contextmanager
def dask_client(jobs: int, scheduler: str | None, preload: Sequence[str] = ()) -> Iterator[Any]:
    """A :class:`distributed.Client` for ``--scheduler`` or a LocalCluster of ``jobs`` processes; None for serial.

    The local cluster listens on 127.0.0.1 only (random ports), has no dashboard, and is shut down on exit. On
    Linux its workers are *forked* from this process (Dask's ``distributed.worker.multiprocessing-method: fork``)
    after importing the ``preload`` modules here, so a worker starts with this process's imports instead of a
    fresh interpreter importing numpy, scipy, the control chain ... again (measured on the 2-core machine under
    load: cluster start + first units 5.2 s instead of 14-24 s with ``spawn``). Elsewhere (macOS, Windows, where
    forking a process with threads is unsafe) they are spawned.

    Each local worker's BLAS runs single-threaded (:func:`single_threaded_blas`, run on every worker once the
    cluster is up). Dask's nanny sets ``OPENBLAS_NUM_THREADS=1`` for a spawned worker, but a forked one inherits
    this process's OpenBLAS pool (numpy is already loaded), whose idle threads spin on the other core after every
    call: two pilot workers on two cores then each ran at 0.65x the speed of one (measured: two concurrent
    2-participant pilots 40 s each, 26 s alone; 33-35 s each with one BLAS thread).
    """
    check_jobs(jobs, scheduler)
    if scheduler is None and jobs == 1:
        yield None
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise UserError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        try:
            yield client
        finally:
            client.close()
        return
    import dask

    method = "fork" if sys.platform.startswith("linux") else "spawn"
    if method == "fork":
        for name in preload:
            importlib.import_module(name)
    with dask.config.set({"distributed.worker.multiprocessing-method": method}):
        cluster = LocalCluster(
            n_workers=jobs,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            # no dashboard; the scheduler's small HTTP server (health routes) on a random loopback port, not 8787
            scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
            silence_logs=logging.ERROR,
        )
    try:
        with Client(cluster) as client:
            client.run(single_threaded_blas)
            yield client
    finally:
        cluster.close()


_blas_limits: list[Any] = []  # keeps a worker's threadpoolctl limiter alive for the life of the worker


def single_threaded_blas() -> None:
    """Limit this process's BLAS/OpenMP thread pools to one thread each (threadpoolctl), for the process's life."""
    from threadpoolctl import threadpool_limits

    _blas_limits.append(threadpool_limits(limits=1))


def iter_units(
    fn: Callable[..., Any],
    units: Sequence[tuple[Any, ...]],
    *,
    jobs: int = 1,
    scheduler: str | None = None,
    desc: str = "units",
    unit: str = "unit",
    line: Callable[[int, Any, int], str | None] | None = None,
    client: Any = None,
    preload: Sequence[str] = (),
) -> Iterator[tuple[int, Any]]:
    """``(index, fn(*units[index]))`` as each unit finishes (completion order), serially (``jobs == 1``, no
    scheduler) or as Dask tasks: the one submit / progress loop of the package (:func:`run_units` collects it).

    Units are submitted one per worker thread of the cluster, and the next one as each finishes, so whichever worker
    frees first takes it (greedy list scheduling, Dask's ``as_completed.add`` pattern). Submitting all at once let
    the scheduler place them round-robin before any ran (fewer units than twice the threads are not queued on the
    scheduler): four pilot participants of 16.3 / 12.3 / 17.0 / 13.8 s went 1+3 and 2+4 (33.3 s against 26.1 s);
    one at a time they go 1+4 and 2+3 (30.1 s against 29.3 s).

    ``fn`` must be a module-level function (workers import it by name) and deterministic in its arguments. A tqdm
    bar on a terminal; else ``line(index, result, done_count)`` gives the plain progress line printed on stderr
    (once the caller has handled the result).
    A unit's exception (or the caller leaving the loop early) cancels the rest; the exception is re-raised here.
    ``client`` (from :func:`dask_client`) reuses an open client; ``jobs``, ``scheduler`` and ``preload`` (the
    modules the units import, see :func:`dask_client`) are then ignored.
    """
    from tqdm import tqdm

    tty = sys.stderr.isatty()
    bar = tqdm(total=len(units), unit=unit, desc=desc, file=sys.stderr, dynamic_ncols=True, disable=not tty)

    def report(i: int, res: Any, done: int) -> None:
        bar.update(1)
        if not tty and line is not None:
            text = line(i, res, done)
            if text:
                print(text, file=sys.stderr, flush=True)

    try:
        with contextlib.nullcontext(client) if client is not None else dask_client(jobs, scheduler, preload) as client:
            if client is None:
                for i, u in enumerate(units):
                    res = fn(*u)
                    yield i, res
                    report(i, res, i + 1)  # after the caller's handling (its on_done), which the line may show
                return
            from distributed import as_completed

            # one unit in flight per worker thread; the next goes to the first that frees (greedy list scheduling)
            slots = max(1, sum(client.nthreads().values()))
            queue = iter(enumerate(units))
            futures: dict[Any, tuple[int, Any]] = {}
            running = as_completed()

            def submit_next() -> None:
                nxt = next(queue, None)
                if nxt is not None:
                    fut = client.submit(fn, *nxt[1], pure=False)
                    futures[fut.key] = (nxt[0], fut)
                    running.add(fut)

            for _ in range(slots):
                submit_next()
            try:
                for done, fut in enumerate(running, start=1):
                    i, res = futures[fut.key][0], fut.result()
                    submit_next()  # before the caller handles this result, so the worker does not wait for it
                    yield i, res
                    report(i, res, done)
            finally:
                client.cancel([f for _i, f in futures.values() if not f.done()])
    finally:
        bar.close()


def run_units(
    fn: Callable[..., Any],
    units: Sequence[tuple[Any, ...]],
    *,
    jobs: int = 1,
    scheduler: str | None = None,
    desc: str = "units",
    unit: str = "unit",
    on_done: Callable[[int, Any], None] | None = None,
    line: Callable[[int, Any, int], str | None] | None = None,
    client: Any = None,
    preload: Sequence[str] = (),
) -> list[Any]:
    """``[fn(*u) for u in units]`` through :func:`iter_units` (same arguments), in input order.

    ``on_done(index, result)`` runs in this process as each unit finishes (completion order): the one place to
    write shared files.
    """
    results: list[Any] = [None] * len(units)
    it = iter_units(fn, units, jobs=jobs, scheduler=scheduler, desc=desc, unit=unit, line=line, client=client,
                    preload=preload)  # fmt: skip
    for i, res in it:
        results[i] = res
        if on_done is not None:
            on_done(i, res)
    return results


def mapper(
    *,
    client: Any = None,
    jobs: int = 1,
    scheduler: str | None = None,
    desc: str = "units",
    unit: str = "unit",
    line: Callable[[int, Any, int], str | None] | None = None,
) -> Callable[..., Iterator[Any]]:
    """A lazy ``map(fn, *columns)`` on :func:`iter_units` (one unit per row of the columns) for APIs that take a map
    function (:func:`experiment.protocol.fastpath.build_cache`'s ``map_fn``): it yields each result as its unit
    finishes (completion order, not input order), so the caller can save them one by one (an interrupted
    closed-loop cache keeps what it ran)."""

    def map_fn(fn: Callable[..., Any], *columns: Sequence[Any]) -> Iterator[Any]:
        units = list(zip(*columns, strict=True))
        for _i, res in iter_units(fn, units, jobs=jobs, scheduler=scheduler, desc=desc, unit=unit, line=line,
                                  client=client):  # fmt: skip
            yield res

    return map_fn

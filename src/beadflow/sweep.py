"""Batch solves over grids, split into chunks and run on local processes or a Dask cluster.

:func:`sweep` is :func:`beadflow.solve` for large grids: the broadcast points are cut into chunks
(interleaved, so that the slow corners of a map are shared out), each chunk is one vectorised
``solve`` call, and the chunks run

- ``executor="process"`` (default): on all local cores (:class:`concurrent.futures.ProcessPoolExecutor`);
- ``executor="serial"``: one after the other in this process (tests, debugging);
- ``executor="dask"``: on an existing ``dask.distributed`` cluster at ``scheduler`` (the optional
  ``dask`` extra, ``pip install -e ".[dask]"``; the workers need beadflow installed).

The chunking depends only on the number of points, ``workers`` and ``chunk_size``, never on the
executor, so every executor returns bit-for-bit the same result for the same chunking. (The solver
iterates the points of a chunk together, so a different chunking changes ``Q`` at the rounding level,
about 1e-13 relative.) Chunks are large on purpose: the solver's marching bracket for hard points
costs a fixed amount per call, so one chunk per worker of up to 8192 points is fastest, and sweeps of
fewer than 2000 points run as one chunk.

>>> import numpy as np
>>> from beadflow.sweep import sweep
>>> r = sweep(np.logspace(-3, 3, 50)[:, None], S=np.logspace(-1, 6, 40), executor="serial")  # doctest: +SKIP
>>> r.regime.shape                                                                      # doctest: +SKIP
(50, 40)
"""
from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import time
import uuid
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from beadflow import forked
from beadflow.errors import BeadflowError, OptionError
from beadflow.model.result import FIELD_DTYPES, SCALAR_FIELDS, SteadyResult
from beadflow.model.groups import make_groups
from beadflow.model.edge.cache import EdgeCache
from beadflow.model.solve import solve
from beadflow.model.steady.solver import SteadySolver

EXECUTORS = ("process", "serial", "dask")
#: Largest default chunk (points per ``solve`` call; the solver's own internal batch).
CHUNK_MAX = 8192
#: Smallest default chunk: a chunk with hard points costs a fixed ~0.3-1 s, so small sweeps stay whole.
CHUNK_MIN = 1000
GROUPS = ("P", "L", "S", "T", "Phi")


def n_chunks(n: int, workers: int = 1, chunk_size: int | None = None) -> int:
    """Number of chunks for ``n`` points: ``ceil(n / chunk_size)``, or by default the smallest multiple of
    ``workers`` whose chunks hold at most :data:`CHUNK_MAX` points (so each worker gets equal work), but
    no chunk smaller than :data:`CHUNK_MIN` points (fewer chunks for small sweeps)."""
    if n == 0:
        return 0
    if chunk_size is not None:
        if int(chunk_size) < 1:
            raise OptionError("chunk_size", chunk_size, message=f"chunk_size={chunk_size!r}; need at least 1")
        return math.ceil(n / int(chunk_size))
    w = max(1, int(workers))
    return max(1, min(w * math.ceil(n / (w * CHUNK_MAX)), n // CHUNK_MIN))


def chunk_indices(n: int, m: int) -> list[np.ndarray]:
    """Flat point indices of ``m`` chunks: chunk ``k`` holds points ``k, k + m, k + 2m, ...``.

    Interleaving spreads the expensive region of a map (points without a steady state) evenly over
    the chunks, so that the workers finish together.
    """
    return [np.arange(k, n, m) for k in range(m)]


def solve_chunk(groups: dict, solve_kw: dict) -> dict:
    """Solve one chunk (runs in a worker): scalar fields as flat arrays plus the result's metadata.

    Each chunk is solved by its own :class:`~beadflow.model.steady.solver.SteadySolver`, given the edges
    in ``groups["edges"]`` (an :class:`~beadflow.model.edge.cache.EdgeCache`, or ``None``), so a chunk's
    answer does not depend on what its worker solved before.
    A :class:`~beadflow.errors.BeadflowError` comes back as ``{"error": exc}``: the error object itself,
    which pickles whole (class, message, regime, hint...), so the caller re-raises it as it was raised.
    """
    try:
        edges = groups.get("edges")  # a copy per chunk: what one chunk locates is not seen by the next
        solver = SteadySolver(None if edges is None else edges.export())
        r = solver.solve(groups["P"], L=groups["L"], S=groups["S"], T=groups["T"], Phi=groups["Phi"],
                         profiles=False, P_edge=groups.get("P_edge"), **solve_kw)
    except BeadflowError as exc:
        return {"error": exc}
    fields = {name: np.atleast_1d(np.asarray(getattr(r, name))) for name in SCALAR_FIELDS}
    meta = dict(wall=r.wall, method=r.method, effects=r.effects, options=r.options, rtol=r.rtol,
                warnings=list(r.warnings))
    return dict(fields=fields, meta=meta)


def sweep(P, L=0.0, S=None, T=1e-4, Phi=0.05, *, executor: str = "process", workers: int | None = None,
          scheduler=None, chunk_size: int | None = None, progress=None, edges=None, **solve_kw) -> SteadyResult:
    """Solve the reduced model on a broadcast grid of points, in chunks, possibly in parallel.

    Parameters
    ----------
    P, L, S, T, Phi : float or array_like
        The groups, broadcast against each other as in :func:`beadflow.solve`.
    executor : {"process", "serial", "dask"}
        Where the chunks run (see the module docstring). All give identical results for the same
        ``workers`` and ``chunk_size``.
    workers : int, optional
        Parallel workers the chunks are planned for: local processes for ``"process"`` (default all
        cores, ``os.cpu_count()``; ``"serial"`` plans for the same number so that it reproduces the
        default process sweep), the cluster's threads for ``"dask"`` (default: all of them).
    scheduler : str or distributed.Client, optional
        Address of a running Dask scheduler (``tcp://host:8786``), or a client; required for ``dask``.
    chunk_size : int, optional
        Points per ``solve`` call; default: one chunk per worker, split further only above
        :data:`CHUNK_MAX` points (see :func:`n_chunks`).
    progress : callable, optional
        Called with the number of points finished as each chunk completes (in this process).
    edges : EdgeCache or dict, optional
        Edges of existence located already (:attr:`beadflow.SteadySolver.edges`, or its ``export()``),
        handed to the solver of every chunk (a map locates its edges once per column).
    **solve_kw
        Passed to :func:`beadflow.solve` (``wall``, ``method``, ``rtol``, ``max_nodes``, ``P_edge``,
        ``gravity``, ...); ``errors`` defaults to ``"flag"`` here. Profiles are never kept (solve the few
        points you want to look at directly).

    Returns
    -------
    SteadyResult
        Fields of the broadcast shape; ``elapsed_s`` is the wall time of the whole sweep; no profiles.

    Raises
    ------
    OptionError
        Unknown executor, missing scheduler, bad solver options (checked before any work), or the
        ``dask`` extra is not installed.
    BeadflowError
        The Dask scheduler cannot be reached.
    """
    t0 = time.perf_counter()
    if executor not in EXECUTORS:
        raise OptionError("executor", executor, EXECUTORS)
    if "profiles" in solve_kw:
        raise OptionError("profiles", solve_kw["profiles"],
                          message="sweep() keeps no profiles; call beadflow.solve(..., profiles=True) for them")
    solve_kw.setdefault("errors", "flag")
    if workers is not None and int(workers) < 1:
        raise OptionError("workers", workers, message=f"workers={workers!r}; need at least 1")
    if solve_kw.get("wall") == "rigid" and S is None:
        S = np.inf
    P_edge = solve_kw.pop("P_edge", None)  # chunked with the groups
    if edges is not None and not isinstance(edges, EdgeCache):
        edges = EdgeCache(edges)
    # Validate every option on an empty batch, and every group value, before starting any worker.
    empty = np.empty(0)
    solve(empty, L=empty, S=None if S is None else empty, T=empty, Phi=empty, profiles=False, **solve_kw)
    deformable = solve_kw.get("wall", "membrane") != "rigid"
    bending_on = solve_kw.get("bending", "on") in ("on", True)
    g = make_groups(P, L, np.inf if S is None else S, T, Phi, need_S=deformable, need_T=deformable and bending_on)
    arrays = (g.P, g.L, g.S, g.T, g.Phi)
    if P_edge is not None:  # chunked with the groups
        arrays = arrays + (np.broadcast_to(np.asarray(P_edge, dtype=float), g.shape),)
    shape = arrays[0].shape
    flat = [a.ravel() for a in arrays]
    n = flat[0].size

    client, own = (_dask_client(scheduler) if executor == "dask" else (None, False))
    try:
        if workers is None:
            workers = _dask_threads(client) if client is not None else (os.cpu_count() or 1)
        chunks = chunk_indices(n, n_chunks(n, workers, chunk_size))
        tasks = [{g: f[idx] for g, f in zip(GROUPS + ("P_edge",), flat)} for idx in chunks]
        if edges is not None and len(edges):
            for task in tasks:
                task["edges"] = edges
        if client is not None:
            results = _run_dask(tasks, solve_kw, client, progress)
        elif executor == "process" and len(tasks) > 1 and int(workers) > 1:
            results = _run_processes(tasks, solve_kw, workers, progress)
        else:
            results = _run_serial(tasks, solve_kw, progress)
    finally:
        if own:
            client.close()
    return _assemble(results, chunks, n, shape, solve_kw, time.perf_counter() - t0)


def _run_serial(tasks, solve_kw, progress):
    out = []
    for task in tasks:
        out.append(solve_chunk(task, solve_kw))
        if "error" in out[-1]:
            break
        _tick(progress, task)
    return out


def _mp_context():
    """``fork`` while this process has a single thread (fast: nothing to import again, and safe: no lock
    can be held by another thread), else ``forkserver`` (which, like ``spawn``, needs the
    ``if __name__ == "__main__":`` guard in scripts)."""
    if forked.can_fork():
        return multiprocessing.get_context("fork")
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["beadflow.model.steady.solver"])
        return ctx
    return multiprocessing.get_context("spawn")


def _single_threaded_blas():
    """Worker initializer: one BLAS thread per worker process. A forked worker inherits the parent's BLAS
    thread pool; two workers with a multi-threaded BLAS each on two cores fight over them in the dense
    solves (a 100 x 100 map: 4.5 s instead of 1.3 s). The caller's own process is left as it is."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")


def _run_processes(tasks, solve_kw, workers, progress):
    n_workers = min(int(workers), len(tasks))
    out = [None] * len(tasks)
    with ProcessPoolExecutor(max_workers=n_workers, mp_context=_mp_context(),
                             initializer=_single_threaded_blas) as pool:
        futures = {pool.submit(solve_chunk, task, solve_kw): k for k, task in enumerate(tasks)}
        try:
            for fut in as_completed(futures):
                k = futures[fut]
                out[k] = fut.result()
                _tick(progress, tasks[k])
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
    return out


def _dask_client(scheduler):
    """A ``distributed.Client`` for ``scheduler`` and whether this module owns (must close) it."""
    try:
        from distributed import Client
    except ImportError:
        raise OptionError("executor", "dask", message='executor "dask" needs the optional dask extra: '
                          'pip install -e ".[dask]" (or pip install "dask[distributed]")') from None
    if scheduler is None:
        raise OptionError("scheduler", None, message='executor "dask" needs the address of a running scheduler '
                          "(--scheduler tcp://HOST:8786, or a distributed.Client)")
    if isinstance(scheduler, Client):
        return scheduler, False
    try:
        return Client(scheduler, timeout="10s", set_as_default=False), True
    except (OSError, TimeoutError, ValueError) as exc:
        raise BeadflowError(f"could not connect to the Dask scheduler at {scheduler}: {exc}") from None


def _dask_threads(client) -> int:
    workers = client.scheduler_info().get("workers", {})
    return max(1, sum(int(w.get("nthreads", 1)) for w in workers.values()))


def _run_dask(tasks, solve_kw, client, progress):
    from distributed import as_completed as dask_completed

    token = uuid.uuid4().hex[:12]
    keys = [f"beadflow-sweep-{token}-{k}" for k in range(len(tasks))]
    futures = client.map(solve_chunk, tasks, [solve_kw] * len(tasks), key=keys, pure=False)
    index = {f.key: k for k, f in enumerate(futures)}
    out = [None] * len(tasks)
    try:
        for fut in dask_completed(futures, loop=client.loop):
            k = index[fut.key]
            try:
                out[k] = fut.result()
            except ModuleNotFoundError as exc:
                raise BeadflowError(f"a Dask worker could not import beadflow ({exc}); install beadflow in the "
                                    "workers' environment") from None
            _tick(progress, tasks[k])
    except BaseException:
        client.cancel(futures)
        raise
    return out


@contextlib.contextmanager
def progress_bar(total: int, description: str = "solving"):
    """A rich progress bar on stderr for ``total`` points; yields a ``progress(k)`` callback.

    The bar refreshes only when a chunk finishes (no refresh thread), so local workers can still be
    forked cheaply while it is shown. When stderr is not a terminal nothing is drawn.
    """
    from rich.console import Console
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)
    from rich.text import Text

    class Rate(ProgressColumn):
        def render(self, task):
            return Text("" if not task.speed else f"{task.speed:,.0f} points/s")

    console = Console(stderr=True)
    if not console.is_terminal:
        yield lambda k: None
        return
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), Rate(), TimeElapsedColumn(),
                  TextColumn("eta"), TimeRemainingColumn(), console=console, transient=True, auto_refresh=False) as prog:
        task = prog.add_task(description, total=total)
        prog.refresh()
        yield lambda k: prog.update(task, advance=k, refresh=True)


def _tick(progress, task):
    if progress is not None:
        progress(int(task["P"].size))


def _assemble(results, chunks, n, shape, solve_kw, elapsed) -> SteadyResult:
    for res in results:  # the first failing chunk, in chunk order (as the serial path would meet it)
        if "error" in res:
            raise res["error"]
    out = {}
    for name in SCALAR_FIELDS:
        arr = np.empty(n, dtype=FIELD_DTYPES[name])
        for idx, res in zip(chunks, results):
            arr[idx] = res["fields"][name]
        arr = arr.reshape(shape)
        out[name] = arr.item() if arr.ndim == 0 else arr
    if results:
        meta = dict(results[0]["meta"])
        warnings = []
        for res in results:
            warnings += [w for w in res["meta"]["warnings"] if w not in warnings]
        meta["warnings"] = warnings
    else:  # no points: the metadata of an empty solve
        r = solve(np.empty(0), S=np.empty(0), profiles=False, **solve_kw)
        meta = dict(wall=r.wall, method=r.method, effects=r.effects, options=r.options, rtol=r.rtol, warnings=[])
    return SteadyResult(**out, **meta, elapsed_s=elapsed, z=None, profiles={})


__all__ = ["sweep", "progress_bar", "solve_chunk", "chunk_indices", "n_chunks", "EXECUTORS", "CHUNK_MAX"]

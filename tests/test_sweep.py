"""Chunked sweeps: the same numbers on every executor, direct solves agree, options are checked early."""
import sys

import numpy as np
import pytest

import beadflow
from beadflow.errors import OptionError, SolverError
from beadflow.model.result import SCALAR_FIELDS
from beadflow.sweep import CHUNK_MAX, CHUNK_MIN, chunk_indices, n_chunks, sweep

# A small grid crossing every class, including points without a steady state (P/S large).
P = np.logspace(-4, 4, 9)[:, None]
S = np.logspace(-2, 6, 7)[None, :]
KW = dict(T=1e-4, Phi=0.05, rtol=1e-6, max_nodes=256)


def assert_identical(a, b):
    for name in SCALAR_FIELDS:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert x.shape == y.shape, name
        if x.dtype.kind == "f":
            assert np.array_equal(x, y, equal_nan=True), name
        else:
            assert np.array_equal(x, y), name


@pytest.fixture(scope="module")
def serial():
    return sweep(P, S=S, executor="serial", workers=2, chunk_size=32, **KW)


def test_grid_has_every_kind_of_point(serial):
    status = set(np.ravel(serial.status))
    regimes = set(np.ravel(serial.regime))
    assert {"ok", "no-steady-state"} <= status
    assert {"darcy", "sub-darcy", "plateau", "super-darcy", "none"} <= regimes
    assert serial.shape == (9, 7) and serial.profiles == {} and serial.wall == "membrane"


def test_process_executor_is_identical_to_serial(serial):
    ticks = []
    r = sweep(P, S=S, executor="process", workers=2, chunk_size=32, progress=ticks.append, **KW)
    assert_identical(r, serial)
    assert sum(ticks) == P.size * S.size and len(ticks) == 2  # 63 points in chunks of at most 32


def test_sweep_matches_direct_solves(serial):
    direct = beadflow.solve(P, S=S, errors="flag", profiles=False, **KW)
    assert np.array_equal(np.asarray(direct.status), np.asarray(serial.status))
    ok = np.asarray(direct.status) == "ok"
    assert np.allclose(np.asarray(serial.Q)[ok], np.asarray(direct.Q)[ok], rtol=1e-9, atol=0)
    assert np.array_equal(np.asarray(direct.regime), np.asarray(serial.regime))


def test_another_chunking_differs_only_by_rounding(serial):
    r = sweep(P, S=S, executor="serial", **KW)  # one chunk
    ok = np.asarray(r.status) == "ok"
    assert np.array_equal(np.asarray(r.status), np.asarray(serial.status))
    assert np.allclose(np.asarray(r.Q)[ok], np.asarray(serial.Q)[ok], rtol=1e-10, atol=0)


def test_chunks_cover_every_point_once_and_balance():
    for n, w, size in ((1, 2, None), (10, 2, None), (2500, 2, None), (20000, 2, None), (100000, 3, None),
                       (37, 1, 5)):
        m = n_chunks(n, w, size)
        idx = np.concatenate(chunk_indices(n, m))
        assert np.array_equal(np.sort(idx), np.arange(n))
        sizes = [c.size for c in chunk_indices(n, m)]
        assert max(sizes) - min(sizes) <= 1
        if size is None:
            assert max(sizes) <= CHUNK_MAX and (m % w == 0 or min(sizes) >= CHUNK_MIN or m == 1)
        else:
            assert max(sizes) <= size
    assert n_chunks(0) == 0 and n_chunks(10, 2) == 1 and n_chunks(2500, 2) == 2 and n_chunks(20000, 2) == 4


def test_scalars_broadcast_and_rigid_without_S():
    r = sweep(890.0, S=1e4, executor="serial")
    d = beadflow.solve(890.0, S=1e4)
    assert isinstance(r.Q, float) and r.regime == d.regime and r.Q == pytest.approx(d.Q, rel=1e-12)
    rig = sweep(np.array([1.0, 10.0]), wall="rigid", executor="serial")
    assert np.allclose(rig.Q, beadflow.solve(np.array([1.0, 10.0]), wall="rigid").Q, rtol=1e-12)


@pytest.mark.parametrize("kw,match", [
    (dict(executor="threads"), "allowed: process, serial, dask"),
    (dict(executor="dask"), "needs the address of a running scheduler"),
    (dict(profiles=True), "keeps no profiles"),
    (dict(method="spectral"), "allowed: kirchhoff, newton-fd"),
    (dict(workers=0), "need at least 1"),
    (dict(chunk_size=0), "need at least 1"),
])
def test_bad_options_raise_before_any_work(kw, match):
    with pytest.raises(OptionError, match=match):
        sweep(P, S=S, **kw)


def test_missing_S_is_an_option_error():
    with pytest.raises(OptionError, match="S is required"):
        sweep(P, executor="serial")


def test_dask_without_the_extra_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(OptionError, match=r'pip install -e "\.\[dask\]"'):
        sweep(P, S=S, executor="dask", scheduler="tcp://127.0.0.1:1")


def test_dask_executor_on_a_local_cluster_is_identical(serial):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
        ticks = []
        by_address = sweep(P, S=S, executor="dask", scheduler=cluster.scheduler_address, workers=2, chunk_size=32,
                           progress=ticks.append, **KW)
        with distributed.Client(cluster) as client:
            by_client = sweep(P, S=S, executor="dask", scheduler=client, chunk_size=32, **KW)
    assert_identical(by_address, serial)
    assert_identical(by_client, serial)
    assert sum(ticks) == P.size * S.size


@pytest.mark.parametrize("executor", ["serial", "process"])
def test_bad_group_values_raise_before_any_work(executor):
    P = np.logspace(-3, 2, 60)[:, None]
    with pytest.raises(OptionError, match=r"^Phi=2 is out of range"):
        sweep(P, S=np.logspace(-1, 4, 60), Phi=2.0, executor=executor, workers=2)
    with pytest.raises(OptionError, match=r"^S=-1 is out of range"):
        sweep(P, S=-1.0, executor=executor, workers=2)


def test_a_workers_error_reaches_the_caller_whole():
    kw = dict(S=1.0, T=1e-4, Phi=0.05, errors="raise", chunk_size=2)
    P = np.array([0.5, 0.6, 2.0, 0.7])  # P = 2 is beyond the edge of existence at S = 1
    with pytest.raises(SolverError) as direct:
        beadflow.solve(P[2], **{k: v for k, v in kw.items() if k != "chunk_size"})
    with pytest.raises(SolverError) as serial:
        sweep(P, executor="serial", workers=2, **kw)
    with pytest.raises(SolverError) as processes:  # raised in a worker process, pickled back
        sweep(P, executor="process", workers=2, **kw)
    assert str(processes.value) == str(serial.value)
    assert str(serial.value).startswith("wall-driven dilation: no steady state at P=2")
    for exc in (serial.value, processes.value):  # the object itself travels, not a rebuilt message
        assert type(exc) is SolverError
        assert exc.regime == direct.value.regime == "wall-driven dilation"
        assert exc.hint == direct.value.hint == "a stiffer sleeve (larger S) or a lower P"
        assert str(exc).endswith("; try: " + exc.hint)


def _blas_threads():
    import numpy  # noqa: F401  (the BLAS is loaded with numpy)
    from threadpoolctl import threadpool_info

    return [d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"]


def test_worker_processes_run_one_blas_thread_each():
    from concurrent.futures import ProcessPoolExecutor

    from beadflow.sweep import _mp_context, _single_threaded_blas

    with ProcessPoolExecutor(max_workers=1, mp_context=_mp_context(), initializer=_single_threaded_blas) as pool:
        threads = pool.submit(_blas_threads).result()
    assert threads and all(n == 1 for n in threads)


def test_edges_are_handed_to_the_chunks_explicitly_and_change_no_answer(monkeypatch):
    from beadflow.model.edge import limit
    from beadflow.model.steady.solver import SteadySolver

    P = np.array([0.5, 1.2, 1.5, 2.0])  # below, near and beyond the edge at S = 1 (P* = 1.306)
    plain = sweep(P, S=1.0, executor="serial", chunk_size=2)
    located = SteadySolver()
    located.existence_limit(1.0, rtol=limit.EDGE_RTOL)

    def no_edge(*a, **k):
        raise AssertionError("a chunk located the edge again")

    monkeypatch.setattr(limit, "_edge", no_edge)
    handed = sweep(P, S=1.0, executor="serial", chunk_size=2, edges=located.edges)
    assert list(handed.status) == list(plain.status) == ["ok", "ok", "no-steady-state", "no-steady-state"]
    for name in SCALAR_FIELDS:
        a, b = np.asarray(getattr(handed, name)), np.asarray(getattr(plain, name))
        if a.dtype.kind == "f":
            np.testing.assert_allclose(a, b, rtol=1e-12, equal_nan=True, err_msg=name)
        else:
            assert list(a) == list(b), name

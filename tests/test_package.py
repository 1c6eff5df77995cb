"""The package as a guest in someone else's process: a cheap import that changes nothing, one version."""
import importlib.metadata
import json
import os
import subprocess
import sys

import beadflow

PROBE = """
import json, os, sys
import beadflow
before = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "MPLBACKEND")}
heavy = sorted(m for m in ("numpy", "scipy", "pandas", "matplotlib", "lmfit", "pint") if m in sys.modules)
print(json.dumps({"env": before, "heavy": heavy, "version": beadflow.__version__}))
"""


def _clean_env():
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "MPLBACKEND")}
    return env


def test_import_sets_nothing_and_loads_nothing_heavy():
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=_clean_env(), check=True)
    got = json.loads(out.stdout)
    assert got["env"] == {"OPENBLAS_NUM_THREADS": None, "OMP_NUM_THREADS": None, "MKL_NUM_THREADS": None,
                          "MPLBACKEND": None}
    assert got["heavy"] == []


def test_solve_loads_on_first_use():
    r = beadflow.solve(1.0, S=1e4, T=1e-4, Phi=0.05)
    assert r.status == "ok" and r.Q > 0
    assert "solve" in dir(beadflow)


def test_one_version_everywhere():
    assert beadflow.__version__ == importlib.metadata.version("beadflow")


def test_cli_sets_single_threaded_blas_and_agg_unless_told():
    code = ("import os, beadflow.cli; print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['MPLBACKEND'])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_clean_env(), check=True)
    assert out.stdout.split() == ["1", "Agg"]
    env = {**_clean_env(), "OPENBLAS_NUM_THREADS": "2"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.split() == ["2", "Agg"]


def test_library_figures_leave_the_backend_alone():
    code = ("import sys, matplotlib; matplotlib.use('svg'); from beadflow import maps; "
            "m = maps.compute_map('P-S', resolution=3, executor='serial'); fig = maps.plot_map(m); "
            "print(matplotlib.get_backend(), type(fig).__name__, 'matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_clean_env())
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["svg", "Figure", "False"]


def test_the_package_docstring_example():
    import doctest

    failed, tried = doctest.testmod(beadflow, raise_on_error=False, verbose=False)
    assert tried >= 2 and failed == 0


def test_every_public_name_resolves():
    """Each name in ``beadflow.__all__`` loads from the module the lazy table names (a moved module fails here)."""
    code = ("import beadflow, types; missing = [n for n in beadflow.__all__ if getattr(beadflow, n) is None]; "
            "print(len(beadflow.__all__), missing, isinstance(beadflow.transient, types.ModuleType))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    n, rest = out.stdout.split(" ", 1)
    assert int(n) == len(beadflow.__all__) and rest.split() == ["[]", "True"]

"""The recovery study of the stiffness exponent ``n``: one SYNTHETIC rigid run made with ``M = (4/9) phi^-n``,
ingested and fitted with ``--law power`` (shared by tests/fit/test_law_fit.py and benchmarks/recovery_law.py)."""
from __future__ import annotations

import shutil
import time

import numpy as np
import pandas as pd

from beadflow.fit import FitSettings, fit_rigid, load_run
from beadflow.fit.flow import flow_rate
from beadflow.fit.model import law_specs
from tests.fit.conftest import TRUE_E_S, TRUE_PHI, generated
from tests.lab.samples import REALISTIC

#: The campaign: the paper's set-up (tests/lab/samples.py, every artefact on), ten 30 s steps from 20 to
#: 2000 mbar. A stiffer bed lets up to 3.5 times the paper's flow through (1.3 mL/s at the top): the beaker
#: is emptied at 200 g of its 1 kg, and a reading is unstable for 10 ms after a drop lands (with 0.1 s, the
#: drops of 50 mg, 0.04 s apart, leave no stable reading above 1 mL/s).
TRUE_N = 1.5
CAMPAIGN = {"steps": 10, "capacity": "1 kg"}
ARTEFACTS = {**REALISTIC, "emptying": "200 g", "unstable": "0.01 s"}
#: The 95 % interval: profile likelihood at 1.96 sigma (and the linear one, 1.96 standard errors).
Z95 = 1.959963984540054


PHI, E_S, N = TRUE_PHI, TRUE_E_S, TRUE_N


def synthetic(src, dst, seed=0, n=N, m=None):
    """The example's rigid steps with flows of the model at ``(PHI, E_S, n, m)`` plus seeded noise."""
    shutil.copytree(src, dst)
    run = load_run(dst)
    c = run.constants
    t = pd.read_csv(dst / "steps.csv")
    q = flow_rate(t["p_inlet_Pa"].to_numpy(float), PHI, E_S, c.weight, c.conductance, **law_specs(n, m))
    rng = np.random.default_rng(seed)
    t["q_m3_per_s"] = q + rng.standard_normal(q.size) * t["q_stderr_m3_per_s"].to_numpy(float)
    t.to_csv(dst / "steps.csv", index=False)
    return dst, q, run


def study_row(tmp, seed: int, n: float = TRUE_N) -> dict:
    """Generate, ingest and fit one run (seed ``seed``, true exponent ``n``); the row of the study."""
    out, truth = generated(tmp, "rigid", seed=seed, artefacts=ARTEFACTS, elastic_law=f"power:n={n:g}", **CAMPAIGN)
    t0 = time.perf_counter()
    f = fit_rigid(out, FitSettings(law="power", sigmas=(Z95,)))
    elapsed = time.perf_counter() - t0
    lo, hi = f.intervals["n"][f"{Z95:g}sigma"]
    err = f.exponent_stderr["n"]
    fn = f.exponents["n"]
    return dict(n_true=n, seed=seed, n=fn, n_stderr=err, lo95=lo, hi95=hi,
                covered95=lo is not None and hi is not None and lo <= n <= hi,
                linear_covered95=err is not None and abs(fn - n) <= Z95 * err,
                z_n=(fn - n) / err if err else float("nan"),
                z_Phi=(f.Phi - TRUE_PHI) / f.Phi_stderr if f.Phi_stderr else float("nan"),
                z_E_s=(f.E_s - TRUE_E_S) / f.E_s_stderr if f.E_s_stderr else float("nan"),
                n_steps=f.n_steps, fit_s=elapsed, warnings=len(f.warnings), error="")


def summary(rows) -> dict:
    """Bias and coverage over rows: mean of ``n - n_true``, its standard error, coverage counts."""
    ok = [r for r in rows if not r.get("error")]
    d = np.array([float(r["n"]) - float(r["n_true"]) for r in ok])
    return {"seeds": len(ok), "failed": len(rows) - len(ok), "bias": float(np.mean(d)),
            "bias_stderr": float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan"),
            "median_stderr": float(np.median([float(r["n_stderr"]) for r in ok])),
            "covered95": sum(str(r["covered95"]) == "True" for r in ok),
            "linear_covered95": sum(str(r["linear_covered95"]) == "True" for r in ok)}


__all__ = ["PHI", "E_S", "N", "synthetic", "TRUE_N", "CAMPAIGN", "ARTEFACTS", "Z95", "study_row", "summary"]

"""The report's transient section: the model's outflow against time with the measured flows, settling per step."""
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

import beadflow
from beadflow.lab.scene import Scene
from beadflow.report.build import Figure, Table
from beadflow.report.format import DisplayUnits
from beadflow.report.transient import run_holds, transient_section
from tests.fit.conftest import ingest_to
from tests.lab.samples import make_run

TRUE_PHI, TRUE_E_S = 0.15, 2.5e4


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("transient-section")
    folder, _ = make_run(tmp / "run", pressures=["20 mbar", "200 mbar", "800 mbar"], seed=4)
    out = ingest_to(folder, tmp / "out")
    ing = SimpleNamespace(dir=out, steps=pd.read_csv(out / "steps.csv"))
    return SimpleNamespace(fit={"Phi": TRUE_PHI, "E_s_Pa": TRUE_E_S}, units=DisplayUnits(), ingests={"rigid-test": ing},
                           data={})


def test_section_has_the_figure_the_table_and_the_numbers(campaign):
    sec = transient_section(campaign)
    kinds = [type(p) for p in sec.parts]
    assert Figure in kinds and Table in kinds
    tab = next(p for p in sec.parts if isinstance(p, Table))
    assert len(tab.rows) == 3 and "settling 0.1% (s)" in tab.columns
    assert not any("[" in col for col in tab.columns)  # units in parentheses, as everywhere in the report
    runs = campaign.data["transient"]["runs"]["rigid-test"]
    assert all(r["settled"] and r["flag"] == "" for r in runs)  # 30 s holds of 1.5 mm beads
    assert "Every step settled" in sec.parts[-1].text


def test_the_model_flow_ends_each_hold_at_the_steady_flow_and_meets_the_measured_flow(campaign):
    ing = campaign.ingests["rigid-test"]
    scene = Scene.load(ing.dir / "run.toml")
    table, (t, q) = run_holds(scene, ing.steps, TRUE_E_S, TRUE_PHI, wall="rigid")
    steady = beadflow.solve(scene.P(ing.steps["p_inlet_Pa"].to_numpy(float), TRUE_E_S), L=scene.L(TRUE_E_S), Phi=TRUE_PHI,
                            wall="rigid", rtol=1e-10)
    q_ss = scene.dimensional_flow(steady.Q, TRUE_E_S)
    ends = np.append(ing.steps["t_change_s"].to_numpy(float)[1:], ing.steps["t_end_s"].iloc[-1]) - 0.5  # settled long before
    q_end = np.interp(ends, t, q)
    assert q_end == pytest.approx(q_ss, rel=1e-4)
    measured = ing.steps["q_m3_per_s"].to_numpy(float)
    assert np.all(np.abs(measured - q_end) < 4 * ing.steps["q_stderr_m3_per_s"].to_numpy(float) + 0.01 * q_end)
    # the figure's flow is the hold check's own simulation: the same table as without it
    from beadflow.fit.transient import hold_check

    alone = hold_check(scene, ing.steps, TRUE_E_S, TRUE_PHI, wall="rigid", cells=64)
    pd.testing.assert_frame_equal(table, alone)
    # and it is drawn between each change and its window too, not only over the windows
    first_window = float(ing.steps["t_start_s"].iloc[0])
    assert np.sum((t > float(ing.steps["t_change_s"].iloc[0])) & (t < first_window)) >= 20


def test_the_section_runs_the_wall_the_prediction_uses(campaign):
    from types import SimpleNamespace

    from beadflow.report.transient import run_model

    pred = SimpleNamespace(summary={"wall": "coupled"},
                           effects={"ledgers": [{"solve_options": {"wall": "coupled", "gravity": "off"}}]})
    c = SimpleNamespace(preds={"sleeve": pred}, fit_effects={"model": {"wall": "rigid", "gravity": True}})
    assert run_model(c, "sleeve") == {"wall": "coupled", "gravity": False}
    assert run_model(c, "syringe") == {"wall": "rigid", "gravity": True}  # fitted only: the fit's model

"""The fit with holds checked: short holds named with the effect off, recovered with the effect on."""
import json

import numpy as np
import pandas as pd
import pytest

from beadflow.fit import FitSettings, fit_rigid
from beadflow.fit.campaign import fit_campaign
from tests.fit.conftest import TRUE_E_S, TRUE_PHI, generated

# 0.5 mm beads: relaxation times of 7-13 s against 20 s holds and ingest's 10 s settle
SLOW = dict(changes={"bed.bead_diameter": "0.5 mm"}, hold="20 s", transient="on")
FAST = FitSettings(all_steps=True, sigmas=(), scan_points=(16, 17))


def test_long_holds_leave_the_effect_off_and_the_fit_unchanged(tmp_path):
    out, _ = generated(tmp_path, seed=2, pressures=["20 mbar", "200 mbar", "800 mbar", "2000 mbar"])
    fit = fit_campaign(out, FAST)
    assert not fit.holds.used and fit.holds.iterations == 0
    assert "leaves out" in fit.holds.effect["reason"]
    plain = fit_rigid(out, FAST)
    assert fit.steady.Phi == plain.Phi and fit.steady.E_s == plain.E_s
    assert all(s["settled"] for s in fit.holds.steps)
    fit.save(tmp_path / "fit", figure=False)
    assert len(pd.read_csv(tmp_path / "fit" / "holds.csv")) == 4
    assert json.loads((tmp_path / "fit" / "fit.json").read_text())["holds"]["effect"]["effect"] == "transient"
    # the check's model outflow and how it was made survive the fit folder, to the bit (the report draws them)
    from beadflow.fit.result import CampaignFit

    back = CampaignFit.load(tmp_path / "fit").holds
    (name, (t, q)), = fit.holds.flows.items()
    assert np.array_equal(back.flows[name][0], t) and np.array_equal(back.flows[name][1], q)
    assert back.models == fit.holds.models and back.models[name]["wall"] == "rigid"
    assert back.models[name]["Phi"] == fit.steady.Phi and back.models[name]["cells"] == 96
    pd.testing.assert_frame_equal(back.run_table(name), fit.holds.run_table(name))


@pytest.mark.slow
def test_short_holds_are_reported_with_the_effect_off_and_recovered_with_it_on(tmp_path):
    z_on, z_off = [], []
    for seed in (1, 2, 3):
        out, truth = generated(tmp_path / f"s{seed}", seed=seed, **SLOW)
        off = fit_campaign(out, FAST, holds="off")
        assert any("the holds were short" in w for w in off.warnings)
        assert "the holds were short" in off.report()
        on = fit_campaign(out, FAST, holds="auto")
        assert on.holds.used and on.holds.max_factor_change <= 1e-5
        assert 1 <= on.holds.iterations <= 6
        for fit, z in ((on.steady, z_on), (off.steady, z_off)):
            z.append(((fit.Phi - TRUE_PHI) / fit.Phi_stderr, (fit.E_s - TRUE_E_S) / fit.E_s_stderr))
    z_on, z_off = np.array(z_on), np.array(z_off)
    assert np.all(np.abs(z_on) < 2.0), z_on
    # the steady fit of the same data is biased (up in Phi, down in E_s: the expelled water adds to each
    # window's flow): the window-mean model moves every seed by over half a standard error, towards the truth
    assert np.all(z_off[:, 0] - z_on[:, 0] > 0.5) and np.all(z_on[:, 1] - z_off[:, 1] > 0.5), (z_on, z_off)
    assert np.all(np.abs(z_on.mean(axis=0)) < 0.6 * np.abs(z_off.mean(axis=0))), (z_on, z_off)


def test_the_steady_fit_is_called_biased_when_the_relaxation_fit_disagrees():
    """issue 20: the campaign warns when the relaxation fit's values are far from the steady fit's and says
    which values predict uses; within the errors it says nothing."""
    from types import SimpleNamespace

    from beadflow.fit.campaign import relaxation_bias

    steady = SimpleNamespace(Phi=0.15, Phi_stderr=0.001, E_s=25e3, E_s_stderr=100.0)

    def relax(Phi, E_s):
        return SimpleNamespace(values={"Phi": Phi, "E_s_Pa": E_s}, stderr={"Phi": 0.001, "E_s_Pa": 100.0},
                               k_factor=1.4)

    assert relaxation_bias(steady, relax(0.152, 25.1e3)) == []  # 1.4 and 0.7 combined standard errors
    (w,) = relaxation_bias(steady, relax(0.16, 25.1e3))
    assert "Phi = 0.15 against 0.16 (7.07 standard errors apart)" in w and "E_s =" not in w.split("(the")[0]
    assert "predict uses the steady fit's values (Phi = 0.15, E_s = 25000 Pa)" in w and "factor is 1.4" in w

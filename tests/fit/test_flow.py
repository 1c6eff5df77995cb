"""The dimensional flow of a run: every E_s-dependent group moves with E_s, limits, walls."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import beadflow
from beadflow.errors import InputError, OptionError
from beadflow.fit.flow import RunConstants, flow_rate, model_wall
from beadflow.lab.scene import Scene
from tests.lab.samples import tables

RIGID = Scene.from_dict(tables("rigid"), source="run.toml")
FLEX = Scene.from_dict(tables("flexible"), source="run.toml")
STIFF_SYRINGE = Scene.from_dict(tables("rigid", **{"wall.youngs_modulus": "1.5 GPa", "wall.thickness": "1.5 mm",
                                                   "wall.poisson_ratio": 0.4}), source="run.toml")
P_INLET = np.geomspace(2e3, 2e5, 9)


def test_rigid_flow_is_the_solver_through_the_scene():
    c = RunConstants.from_scene(RIGID)
    for E_s in (8e3, 2.5e4, 3e5):
        r = beadflow.solve(**RIGID.model_inputs(E_s, P_INLET), Phi=0.15)
        expected = RIGID.dimensional_flow(r.Q, E_s)
        got = flow_rate(P_INLET, 0.15, E_s, c.weight, c.conductance)
        np.testing.assert_allclose(got, expected, rtol=1e-12)


def test_membrane_flow_is_the_solver_with_the_sleeve_groups():
    c = RunConstants.from_scene(FLEX)
    assert c.wall == "membrane"
    p = np.geomspace(3e3, 3e4, 5)
    for E_s in (2e4, 3e4):
        g = FLEX.groups(E_s, p)
        r = beadflow.solve(g["P"], L=g["L"], S=g["S"], T=g["T"], Phi=0.15, wall="membrane")
        got = flow_rate(p, 0.15, E_s, c.weight, c.conductance, c.stiffness, c.bending)
        np.testing.assert_allclose(got, FLEX.dimensional_flow(r.Q, E_s), rtol=1e-10)
        assert c.groups(p, 0.15, E_s)["S"] == pytest.approx(g["S"])


@settings(max_examples=40, deadline=None)
@given(Phi=st.floats(0.02, 0.6), E_s=st.floats(1e3, 1e6), k=st.floats(0.2, 5.0))
def test_only_ratios_to_E_s_matter(Phi, E_s, k):
    # P, L and the flow scale all move with E_s: scaling E_s, P* and rho g l0 together scales the flow
    w, c = 900.0, 1e-11
    q1 = flow_rate(P_INLET, Phi, E_s, w, c)
    q2 = flow_rate(k * P_INLET, Phi, k * E_s, k * w, c)
    np.testing.assert_allclose(q2, k * q1, rtol=1e-10)


def test_darcy_and_plateau_limits():
    c = RunConstants.from_scene(RIGID)
    Phi, E_s = 0.15, 2.5e4
    low = np.array([1e-3, 1e-2])  # Pa: P + L tiny
    np.testing.assert_allclose(flow_rate(low, Phi, 1e9, c.weight, c.conductance), c.darcy_flow(low, Phi), rtol=1e-5)
    high = flow_rate(np.array([1e9]), Phi, E_s, c.weight, c.conductance)
    assert high[0] == pytest.approx(c.plateau_flow(Phi, E_s), rel=1e-4)
    # the Darcy flow does not depend on E_s; the plateau is proportional to it
    assert c.plateau_flow(Phi, 2 * E_s) == pytest.approx(2 * c.plateau_flow(Phi, E_s))


def test_a_stiff_syringe_is_nearly_rigid():
    c = RunConstants.from_scene(STIFF_SYRINGE)
    assert c.wall == "membrane" and c.stiffness / 2.5e4 > 1e3
    q_soft = flow_rate(P_INLET, 0.15, 2.5e4, c.weight, c.conductance, c.stiffness, c.bending)
    q_rigid = flow_rate(P_INLET, 0.15, 2.5e4, c.weight, c.conductance)
    assert np.all(q_soft >= q_rigid) and np.allclose(q_soft, q_rigid, rtol=0.03)


def test_points_without_steady_state_are_nan():
    c = RunConstants(weight=890.0, conductance=4e-12, stiffness=2.1e5 / 5, bending=1.6e-7, wall="membrane")
    q = flow_rate(np.array([5e3, 5e5]), 0.15, 2.5e4, c.weight, c.conductance, c.stiffness, c.bending)
    assert np.isfinite(q[0]) and np.isnan(q[1])


def test_model_wall_rules():
    assert model_wall(RIGID) == "rigid"
    assert model_wall(STIFF_SYRINGE) == "membrane" and model_wall(STIFF_SYRINGE, "rigid") == "rigid"
    assert model_wall(FLEX) == "membrane" and model_wall(FLEX, "coupled") == "coupled"
    with pytest.raises(OptionError, match="allowed"):
        model_wall(RIGID, "elastic")
    with pytest.raises(InputError, match="wall"):
        model_wall(RIGID, "membrane")
    bare = Scene.from_dict(tables("flexible", wall=None), source="run.toml")
    with pytest.raises(InputError, match=r"key 'wall'"):
        RunConstants.from_scene(bare)


def test_constants_describe_their_units():
    d = RunConstants.from_scene(RIGID).describe()
    assert d["stiffness_Pa"] is None and d["wall"] == "rigid"
    assert d["weight_Pa"] == pytest.approx(RIGID.rho * RIGID.g * RIGID.l0)
    assert d["conductance_m3_per_s_Pa"] == pytest.approx(RIGID.flow_scale(1.0))

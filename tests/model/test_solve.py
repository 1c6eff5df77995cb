"""The batch API: broadcasting, options, errors, and what a result carries."""
import json

import numpy as np
import pytest

import beadflow
from beadflow.errors import OptionError


def test_scalars_in_scalars_out():
    r = beadflow.solve(890.0, S=1e4, T=1e-4, Phi=0.05)
    for name in ("Q", "Q_darcy", "Q_plateau", "max_strain", "contact_margin", "estimated_rel_error"):
        assert isinstance(getattr(r, name), float), name
    assert isinstance(r.compacted, bool) and isinstance(r.regime, str) and isinstance(r.nodes, int)


def test_broadcast_shape_and_equality_with_single_solves():
    P = np.array([0.01, 0.1, 1.0])
    S = np.array([[1e4], [1.0]])
    r = beadflow.solve(P, S=S, Phi=0.05)
    assert r.Q.shape == (2, 3) and r.max_strain.shape == (2, 3) and r.regime.shape == (2, 3)
    assert r.profiles["phi"].shape == (2, 3, len(r.z))
    for i in range(2):
        for j in range(3):
            one = beadflow.solve(P[j], S=S[i, 0], Phi=0.05)
            assert r.Q[i, j] == pytest.approx(one.Q, rel=1e-13)
            assert r[i, j].Q == r.Q[i, j]


def test_a_thousand_point_curve_is_one_vectorised_call():
    P = np.logspace(-4, 3, 1000)
    r = beadflow.solve(P, S=1e4, profiles=False)
    assert r.Q.shape == (1000,) and np.all(r.converged) and not r.profiles
    assert np.all(np.diff(r.Q) > 0)  # the flow rate grows with the pressure on this curve


def test_regime_labels_and_references():
    r = beadflow.solve(np.array([1e-6, 100.0, 890.0]), S=np.array([1e4, 1e7, 1e4]), Phi=0.05)
    assert list(r.regime) == ["darcy", "plateau", "sub-darcy"]
    np.testing.assert_allclose(r.Q_darcy, np.pi * r.P * 0.05**3 / 0.95**2)
    np.testing.assert_allclose(r.Q_plateau, 4 * np.pi * 0.05 / (9 * 0.95**2) * (-0.05 - np.log(0.95)))
    np.testing.assert_allclose(r.varphi, 0.05 / (1 + 9 * r.P * 0.95 / 4))


def test_profiles_are_consistent():
    r = beadflow.solve(890.0, S=1e4, Phi=0.05)
    z, p = r.z, r.profiles
    assert p["phi"][0] == pytest.approx(r.varphi, rel=1e-12) and p["phi"][-1] == pytest.approx(0.05, rel=1e-14)
    assert abs(p["p"][0]) < 1e-6 and p["p"][-1] == pytest.approx(890.0, rel=1e-12)  # pore pressure: 0 -> P
    assert abs(p["D_z"][0]) < 1e-15 and r.length_change == pytest.approx(p["D_z"][-1])
    np.testing.assert_allclose(np.gradient(p["D_z"], z), p["eps_zz"], atol=2e-2)  # D_z' = eps_zz (coarse check)
    uz = (1 + p["eps_zz"]) * (1 - p["phi"]) / 0.95 * r.Q / np.pi
    np.testing.assert_allclose(p["u_z"], uz)
    assert r.max_strain == pytest.approx(np.max(np.abs(p["eps_zz"])))


def test_gravity_and_bending_effects_can_be_switched_off():
    on = beadflow.solve(10.0, L=5.0, S=100.0)
    off = beadflow.solve(10.0, L=5.0, S=100.0, gravity="off")
    assert off.L == 0.0 and off.effects["gravity"] == "off"
    assert off.Q == pytest.approx(beadflow.solve(10.0, L=0.0, S=100.0).Q, rel=1e-14)
    assert on.Q != off.Q
    flat = beadflow.solve(10.0, S=100.0, bending="off")
    assert flat.effects["bending"] == "off" and flat.chi_treatment == "zero-width-layers"


@pytest.mark.parametrize("kw,match", [
    (dict(wall="elastic"), "allowed: rigid, membrane, coupled"),
    (dict(method="euler"), "allowed: kirchhoff, newton-fd"),
    (dict(gravity="maybe"), "allowed: on, off"),
    (dict(Phi=1.2), "Phi=1.2 is out of range"),
    (dict(S=-1.0), "S=-1 is out of range"),
    (dict(S=None), "S is required"),
    (dict(rtol=1e-20), "rtol=1e-20 is out of range"),
    (dict(errors="ignore"), "allowed: raise, flag"),
])
def test_bad_options_are_refused_with_what_is_allowed(kw, match):
    args = dict(S=1e4)
    args.update(kw)
    with pytest.raises(OptionError, match=match):
        beadflow.solve(1.0, **args)


def test_negative_pressure_is_refused():
    with pytest.raises(OptionError, match="P=-1 is out of range"):
        beadflow.solve(np.array([1.0, -1.0]), S=1e4)


def test_rigid_needs_no_S_and_newton_fd_refuses_zero_width_layers():
    assert beadflow.solve(5.0, wall="rigid").status == "ok"
    with pytest.raises(OptionError, match="needs method='kirchhoff'"):
        beadflow.solve(5.0, S=10.0, method="newton-fd", bending="off")


def test_result_round_trips_through_a_dictionary_and_json():
    r = beadflow.solve(np.array([1.0, 890.0]), S=1e4)
    back = type(r).from_dict(json.loads(r.to_json(profiles=True)))
    np.testing.assert_array_equal(back.Q, r.Q)
    assert list(back.regime) == list(r.regime) and back.effects == r.effects
    assert back.nodes.dtype.kind == "i" and back.compacted.dtype == bool
    np.testing.assert_array_equal(back.profiles["phi"], r.profiles["phi"])
    d = json.loads(r[1].to_json())
    for key in ("Q", "Q_darcy", "Q_plateau", "max_strain", "contact_margin", "compacted", "valid_small_strain",
                "regime", "wall", "method", "nodes", "iterations", "estimated_rel_error", "elapsed_s"):
        assert key in d


def test_profiles_of_one_point():
    r = beadflow.solve(890.0, S=1e4, profiles=True)
    assert r.profile("phi", 1.0) == pytest.approx(0.05, rel=1e-10)


def test_reruns_reproduce_numbers_exactly():
    a = beadflow.solve(np.logspace(-2, 2, 50), S=1e3, Phi=0.1)
    b = beadflow.solve(np.logspace(-2, 2, 50), S=1e3, Phi=0.1)
    np.testing.assert_array_equal(a.Q, b.Q)


@pytest.mark.parametrize("bad", [dict(P=-1.0), dict(P=np.inf), dict(L=-2.0), dict(S=0.0), dict(S=np.nan),
                                 dict(T=0.0), dict(Phi=1.0), dict(Phi=0.0), dict(P=np.float64(-3.0))])
def test_a_single_point_given_as_numbers_is_refused_like_an_array_of_one(bad):
    args = dict(P=1.0, L=0.0, S=1e4, T=1e-4, Phi=0.05)
    args.update(bad)
    with pytest.raises(OptionError) as as_number:
        beadflow.solve(**args)
    with pytest.raises(OptionError) as as_array:
        beadflow.solve(**{k: np.array([v]) for k, v in args.items()})
    assert str(as_number.value) == str(as_array.value)


@pytest.mark.parametrize("P, S", [(890.0, 1e4), (1.5, 1.0)])  # solved; no steady state (NaN fields)
def test_a_single_point_carries_the_fields_of_the_same_point_in_a_batch(P, S):
    one = beadflow.solve(P, S=S, errors="flag", profiles=False)
    for other in (beadflow.solve(np.float64(P), S=np.int64(S), errors="flag", profiles=False),
                  beadflow.solve(np.array(P), S=S, errors="flag", profiles=False)):
        assert other.Q == one.Q or (np.isnan(other.Q) and np.isnan(one.Q))
    row = beadflow.solve(np.array([P, P]), S=S, errors="flag", profiles=False)[0]
    names = ["Q", "Q_darcy", "Q_plateau", "Q_asymptotic", "asymptotic_valid", "varphi", "max_strain", "contact_margin",
             "contact_ok", "compacted", "valid_small_strain", "regime", "length_change", "estimated_rel_error",
             "status", "nodes", "iterations", "chi_treatment"]
    for name in names:  # every field, however the point was decided (the edge located before or not)
        a, b = getattr(one, name), getattr(row, name)
        assert type(a) is type(b), name
        if isinstance(a, float):
            assert a == pytest.approx(b, rel=1e-12, nan_ok=True), name
        else:
            assert a == b, name

"""The generator's relaxation components: the time-dependent model when the transient effect is on."""
import numpy as np
import pytest

from beadflow.errors import InputError
from beadflow.lab import relaxation as rx
from beadflow.lab.protocol import time_scale
from beadflow.lab.simulate import STREAMS, relaxation, run_physics, simulate
from beadflow.model.transient import Protocol, simulate as transient_simulate
from tests.lab.samples import make_simulation

# small beads: relaxation times of several seconds, a steady inlet (refilled reservoir, no controller noise)
SLOW = {"bed.bead_diameter": "0.5 mm", "reservoir.refilled": True}


def streams(seed=0):
    return {n: np.random.default_rng(s) for n, s in zip(STREAMS, np.random.SeedSequence(seed).spawn(len(STREAMS)))}


def test_with_the_effect_on_the_outflow_is_the_transient_models_q_out():
    sim = make_simulation(artefacts={"settling": True}, pressures=["20 mbar", "200 mbar"], changes=SLOW,
                          transient="on", hold="20 s")
    tr = run_physics(sim, streams())
    s = sim.scene
    unit = time_scale(s, sim.E_s)
    assert tr.tau[2] > 2.0  # the 20 s holds are short against ~7 tau
    # independent run of the model (its own output times) through the same steady inlet pressures
    P = s.P(tr.p_hat, sim.E_s)
    holds = np.diff(np.append(sim.t_change, tr.t[-1])) / unit
    tau = np.linspace(1e-3, 2 * holds[0] - 1e-3, 400)
    tau = tau[np.abs(tau - holds[0]) > 1e-3]
    r = transient_simulate(Protocol.from_steps(list(zip(P[1:], holds)), P0=float(P[0])), L=s.L(sim.E_s), Phi=sim.Phi,
                           wall="rigid", times=tau, cells=128, error_estimate=False)
    t = tau * unit + sim.t_change[0]
    mass_model = s.rho * float(s.dimensional_flow(1.0, sim.E_s)) * unit * r.fluid_expelled
    mass_model += s.rho * np.interp(sim.t_change[0], tr.t, tr.outflow)
    mass_gen = s.rho * np.interp(t, tr.t, tr.outflow)
    assert mass_gen == pytest.approx(mass_model, rel=2e-3, abs=1e-3 * mass_model[-1])
    # the rate, away from the instant of each step
    q_model = s.rho * s.dimensional_flow(r.Q_out, sim.E_s)
    q_gen = s.rho * np.interp(t, tr.t, tr.q_out)
    away = np.abs(tau - holds[0]) > 0.1 * holds[0] + 0.0
    away &= tau > 0.1 * holds[0]
    assert q_gen[away] == pytest.approx(q_model[away], rel=5e-3)
    # and it is not the first-order relaxation: that one differs by more than the match above
    fo = run_physics(make_simulation(artefacts={"settling": True}, pressures=["20 mbar", "200 mbar"], changes=SLOW,
                                     hold="20 s"), streams())
    q_fo = s.rho * np.interp(t, fo.t, fo.q_out)
    assert np.max(np.abs(q_fo[away] / q_model[away] - 1)) > 0.02


def test_components_off_first_order_and_transient_are_chosen_by_settling_and_the_effect():
    base = dict(pressures=["20 mbar", "60 mbar"], changes=SLOW, hold="20 s")
    pick = lambda sim: type(relaxation(sim, np.array([1e3, 3e3, 7e3]), np.ones(3), np.ones(3), 50.0))
    assert pick(make_simulation(artefacts={}, transient="on", **base)) is rx.Instant
    assert pick(make_simulation(artefacts={"settling": True}, **base)) is rx.FirstOrder
    assert pick(make_simulation(artefacts={"settling": True}, transient="on", **base)) is rx.TimeDependent
    # auto: the 20 s holds with a 10 s settle are short for 0.5 mm beads, and the ledger says so
    auto = make_simulation(artefacts={"settling": True}, transient="auto", **base)
    assert pick(auto) is rx.TimeDependent
    from beadflow.lab.simulate import model_effects
    d = model_effects(auto)["transient"]
    assert d.used and "settling to 0.1%" in d.reason and d.holds
    with pytest.raises(InputError, match="allowed: auto, on, off"):
        make_simulation(artefacts={"settling": True}, transient="maybe", **base)


def test_off_leaves_the_generated_logs_unchanged(tmp_path):
    kw = dict(pressures=["20 mbar", "200 mbar"], seed=5)
    a = simulate(make_simulation(**kw), tmp_path / "a")
    b = simulate(make_simulation(transient="off", **kw), tmp_path / "b")
    for name in ("pressure.txt", "balance.txt", "run.toml"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert a["effects"] == b["effects"] and not b["effects"]["effects"][-1]["used"]

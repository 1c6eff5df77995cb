"""Figures and tables of a time-dependent run (:class:`beadflow.model.transient.TransientResult`)."""
from __future__ import annotations

import numpy as np

from beadflow.plotting import subplots


def history_frame(r):
    """Histories at the output times: ``t, P, Q_out, Q_in, volume_change, fluid_expelled, fluid_in, length_change``."""
    import pandas as pd

    return pd.DataFrame({k: getattr(r, k) for k in ("t", "P", "Q_out", "Q_in", "volume_change", "fluid_expelled",
                                                    "fluid_in", "length_change")})


def profile_frame(r, n: int = 8):
    """Porosity profiles in long form ``t, z, phi`` at ``n`` output times spread in log time (and the last)."""
    import pandas as pd

    idx = profile_indices(r.t, n)
    rows = [pd.DataFrame({"t": r.t[i], "z": r.z, "phi": r.phi[i]}) for i in idx]
    return pd.concat(rows, ignore_index=True)


def holds_frame(r):
    """One row per hold: pressures, steady and hold-end flow, bias and settling times."""
    import pandas as pd

    rows = []
    for k, h in enumerate(r.holds):
        rows.append(dict(step=k + 1, t_start=h["t_start"], hold=h["t_end"] - h["t_start"], P_before=h["P_before"], P=h["P"],
                         Q_steady=h["Q_steady"], Q_end=h["Q_end"], bias=h["bias"],
                         settling_1pct=h["settling_time"]["1%"], settling_01pct=h["settling_time"]["0.1%"],
                         settled_01pct=h["settled"]["0.1%"]))
    return pd.DataFrame(rows)


def profile_indices(t, n):
    t = np.asarray(t, dtype=float)
    pos = t[t > 0]
    if pos.size == 0:
        return [len(t) - 1]
    targets = np.geomspace(pos.min(), t.max(), n)
    return sorted({int(np.argmin(np.abs(t - x))) for x in targets} | {len(t) - 1})


def figure(r, *, time_label: str = "t  [mu l0^2 / (k_bar E_s)]", flow_label: str = "|Q|  (dimensionless)"):
    """Flow at the outlet and inlet against time with the steady flows, and porosity profiles."""
    fig, (ax1, ax2) = subplots(1, 2, figsize=(10.0, 4.0), layout="constrained")
    pos = r.t > 0
    ax1.plot(r.t[pos], r.Q_out[pos], label="Q_out (balance)")
    ax1.plot(r.t[pos], r.Q_in[pos], label="Q_in", ls="--")
    for k, h in enumerate(r.holds):
        ax1.hlines(h["Q_steady"], max(h["t_start"], r.t[pos].min()), h["t_end"], colors="k", lw=0.8, ls=":",
                   label="steady" if k == 0 else None)
    ax1.set_xscale("log" if len(r.holds) <= 1 else "linear")
    ax1.set_xlabel(time_label)
    ax1.set_ylabel(flow_label)
    qs = [h["Q_steady"] for h in r.holds] + [float(np.nanmax(r.Q_in))]
    ax1.set_ylim(0, 1.6 * max(qs) if max(qs) > 0 else None)
    ax1.legend(loc="best", fontsize=8)
    for i in profile_indices(r.t, 6):
        ax2.plot(r.z, r.phi[i], label=f"t = {r.t[i]:.3g}")
    ax2.set_xlabel("z (0: outlet)")
    ax2.set_ylabel("phi")
    ax2.legend(loc="best", fontsize=7)
    fig.suptitle(f"transient, wall {r.wall}, est. rel. error {r.estimated_rel_error:.1e}", fontsize=9)
    return fig


# ---------------------------------------------------------------------------------------------- report section
def model_flow(scene, steps, E_s, Phi, *, wall=None, cells: int = 64):
    """The time-dependent model's outflow through an ingested run's steps (as :func:`beadflow.fit.transient.hold_check`
    holds them: each from its ``t_change_s`` to the next, at its inlet pressure, from rest at the first).

    Returns ``(t, q)``: seconds on the pressure clock and m^3/s.
    """
    from beadflow.lab.protocol import time_scale
    from beadflow.model.transient import Protocol, simulate

    st = steps.sort_values("t_change_s").reset_index(drop=True)
    unit = time_scale(scene, E_s)
    t0 = float(st["t_change_s"].iloc[0])
    starts = (st["t_change_s"].to_numpy(float) - t0) / unit
    ends = np.append(starts[1:], (float(st["t_end_s"].iloc[-1]) - t0) / unit)
    P = np.asarray(scene.P(st["p_inlet_Pa"].to_numpy(float), E_s), dtype=float)
    proto = Protocol(np.column_stack([starts, ends]).ravel(), np.repeat(P, 2), 0.0)
    g = scene.groups(E_s)
    wall = wall or scene.model_wall
    kw = dict(S=g["S"], T=g["T"]) if wall != "rigid" else {}
    r = simulate(proto, L=g["L"], Phi=Phi, wall=wall, cells=cells, error_estimate=False, **kw)
    return t0 + r.t * unit, np.asarray(scene.dimensional_flow(r.Q_out, E_s), dtype=float)


def draw_run(name, steps, t, q, units):
    """Measured step flows (over their windows, two standard errors) and the model's outflow against time."""
    u = units
    fig, ax = subplots(1, 1, figsize=(10.0, 3.8), layout="constrained")
    ax.plot(t, u.flow(q), color="C0", lw=1.0, label="model outflow (fitted Phi, E_s)")
    qm = u.flow(steps["q_m3_per_s"].to_numpy(float))
    dq = 2.0 * u.flow(steps["q_stderr_m3_per_s"].to_numpy(float))
    mid = 0.5 * (steps["t_start_s"].to_numpy(float) + steps["t_end_s"].to_numpy(float))
    half = 0.5 * (steps["t_end_s"].to_numpy(float) - steps["t_start_s"].to_numpy(float))
    ax.errorbar(mid, qm, xerr=half, yerr=dq, fmt="none", ecolor="C3", lw=1.2, label="measured window flow (2 s.e.)")
    top = np.nanmax(qm) if np.any(np.isfinite(qm)) else float(np.nanmax(u.flow(q)))
    ax.set_ylim(0, 1.5 * top)  # the model's outflow is unbounded at the instant of each step
    ax.set_xlabel("time on the pressure clock  [s]")
    ax.set_ylabel(f"flow rate  [{u.flow_unit}]")
    ax.set_title(name, fontsize=9)
    ax.legend(loc="upper left", fontsize=8)
    return fig


def transient_section(c):
    """Flow against time for each run with the model's transient at the fitted values, and per step the
    settling time against the hold and the settle window (:func:`beadflow.fit.transient.hold_check`)."""
    from beadflow.errors import BeadflowError
    from beadflow.fit.transient import hold_check
    from beadflow.lab.scene import Scene
    from beadflow.report.build import Heading, Section, Text, figure_from_matplotlib, table

    E_s, Phi = float(c.fit["E_s_Pa"]), float(c.fit["Phi"])
    u = c.units
    sec = Section("Transients within each hold", anchor="transient")
    sec.add(Text("The time-dependent model (docs/transient.md) at the fitted porosity and skeleton modulus, through "
                 "each run's measured steps: its outflow against time with the measured window flows, and per step "
                 "the time the flow takes to settle to 1% and 0.1% of its new steady value against the hold and the "
                 "time after the step at which ingest's averaging window opens. A step whose window-mean flow is off "
                 "the steady flow by more than 0.1% is flagged 'short hold'."))
    data = {}
    for name, ing in c.ingests.items():
        try:
            scene = Scene.load(ing.dir / "run.toml")
            steps = ing.steps[np.isfinite(ing.steps["p_inlet_Pa"].to_numpy(float))]
            held = hold_check(scene, steps, E_s, Phi, cells=64)
            t, q = model_flow(scene, steps, E_s, Phi)
        except BeadflowError as exc:
            sec.add(Text(f"{name}: no transient ({exc})", flag="warning:"))
            continue
        sec.add(Heading(name))
        fig = draw_run(name, steps, t, q, u)
        sec.add(figure_from_matplotlib(fig, f"transient-{name}", f"{name}: the model's outflow against time (blue) "
                                       "and each step's measured flow over its averaging window (red, two standard "
                                       "errors)."))
        fmt_s = lambda v: "not within the hold" if not np.isfinite(v) else f"{v:.3g}"
        rows = [{"step": int(r.step), f"inlet pressure [{u.pressure_unit}]": f"{float(u.pressure(r.p_inlet_Pa)):.4g}",
                 "hold [s]": f"{r.hold_s:.3g}", "window opens [s]": f"{r.settle_s:.3g}",
                 "settling 1% [s]": fmt_s(r.settling_1pct_s), "settling 0.1% [s]": fmt_s(r.settling_01pct_s),
                 "window-mean bias": f"{r.window_bias:+.1e}", "settled": "yes" if r.settled else "no",
                 "flag": r.flag} for r in held.itertuples()]
        sec.add(table(rows, left=("flag",)))
        short = int((held["flag"] == "short hold").sum())
        sec.add(Text(f"{short} of {len(held)} steps had a short hold." if short else
                     f"Every step settled within its hold (largest window-mean bias {np.max(np.abs(held['window_bias'])):.1e})."
                     , flag="warning:" if short else ""))
        data[name] = held.replace({np.nan: None}).to_dict("records")
    c.data["transient"] = {"Phi": Phi, "E_s_Pa": E_s, "runs": data}
    return sec

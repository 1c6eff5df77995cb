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
    fig, (ax1, ax2) = subplots(1, 2, figsize=(10.0, 4.0), layout="margins")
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
#: Model cells of the report's hold check (the time-dependent model's resolution; 64 is ample for the flow).
CELLS = 64
#: Log-spaced times drawn between each change and its window (the window's own samples draw the rest).
FLOW_SAMPLES = 40


def run_holds(scene, steps, E_s, Phi, *, wall, gravity: bool = True):
    """The hold check of one run (:func:`beadflow.fit.transient.hold_check`) and the model's outflow
    ``(t, q)`` (s on the pressure clock, m^3/s), from one simulation on ``wall``."""
    from beadflow.fit.transient import hold_check

    return hold_check(scene, steps, E_s, Phi, wall=wall, gravity=gravity, cells=CELLS, flow_samples=FLOW_SAMPLES)


def draw_run(name, steps, t, q, units, wall):
    """Measured step flows (over their windows, two standard errors) and the model's outflow against time."""
    u = units
    fig, ax = subplots(1, 1, figsize=(10.0, 3.8), layout="margins")
    ax.plot(t, u.flow(q), color="C0", lw=1.0, label=f"model outflow ({wall} wall, fitted Phi and E_s)")
    qm = u.flow(steps["q_m3_per_s"].to_numpy(float))
    dq = 2.0 * u.flow(steps["q_stderr_m3_per_s"].to_numpy(float))
    mid = 0.5 * (steps["t_start_s"].to_numpy(float) + steps["t_end_s"].to_numpy(float))
    half = 0.5 * (steps["t_end_s"].to_numpy(float) - steps["t_start_s"].to_numpy(float))
    ax.errorbar(mid, qm, xerr=half, yerr=dq, fmt="none", ecolor="C3", lw=1.2, label="measured window flow (2 s.e.)")
    top = np.nanmax(qm) if np.any(np.isfinite(qm)) else float(np.nanmax(u.flow(q)))
    ax.set_ylim(0, 1.5 * top)  # the model's outflow is unbounded at the instant of each step
    ax.set_xlabel("time on the pressure clock (s)")
    ax.set_ylabel(f"flow rate ({u.flow_unit})")
    ax.set_title(name.replace("$", r"\$"), fontsize=9)
    ax.legend(loc="upper left", fontsize=8)
    return fig


def bias_text(b) -> str:
    """A window-mean bias (a fraction) as a signed percentage, ``below 0.001 %`` when it is that small."""
    from beadflow.report.format import percent

    if b is None or not np.isfinite(b):
        return "n/a"
    return percent(b) if abs(b) < 1e-5 else ("+" if b > 0 else "") + percent(b)


def seconds_text(v) -> str:
    """A duration in seconds with three significant digits; ``not within the hold`` for NaN."""
    from beadflow.report.format import number

    return "not within the hold" if v is None or not np.isfinite(v) else number(v, 3)


def transient_section(c):
    """Flow against time for each run with the model's transient at the fitted values, on the wall the run is
    predicted with, and per step the settling time against the hold and the settle window."""
    from beadflow.fit.transient import BIAS_LIMIT
    from beadflow.report.build import Heading, Section, Text, figure_from_matplotlib, table
    from beadflow.report.format import column, percent

    u = c.units
    sec = Section("Transients within each hold", anchor="transient")
    sec.add(Text("The time-dependent model (docs/transient.md) at the fitted porosity and skeleton modulus, on the "
                 "wall each run is predicted with, through each run's measured steps: its outflow against time with "
                 "the measured window flows, and per step the time the flow takes to settle to 1% and 0.1% of its "
                 "new steady value against the hold and the time after the step at which ingest's averaging window "
                 f"opens. A step whose window-mean flow is off the steady flow by more than {BIAS_LIMIT:.1%} is "
                 "flagged 'short hold'. This is a check of the holds: the fit and the predictions use the steady "
                 "model (see the effects ledger)."))
    data, models = {}, {}
    for name in c.ingests:
        held = hold_results(c, name)
        if isinstance(held, str):
            sec.add(Text(f"{name}: no transient ({held})", flag="warning:"))
            continue
        table_, (t, q), model = held
        steps = c.ingests[name].steps
        steps = steps[np.isfinite(steps["p_inlet_Pa"].to_numpy(float))]
        sec.add(Heading(f"{name} ({model['wall']} wall)"))
        sec.add(figure_from_matplotlib(draw_run(name, steps, t, q, u, model["wall"]), f"transient-{name}",
                                       f"{name}: the time-dependent model's outflow on the {model['wall']} wall (the "
                                       "wall this run is predicted with) against time (blue), and each step's "
                                       "measured flow over its averaging window (red, two standard errors)."))
        pressures = column(u.pressure(table_["p_inlet_Pa"].to_numpy(float)))
        rows = [{"step": int(r.step), f"inlet pressure ({u.pressure_unit})": p_text,
                 "hold (s)": seconds_text(r.hold_s), "window opens (s)": seconds_text(r.settle_s),
                 "settling 1% (s)": seconds_text(r.settling_1pct_s), "settling 0.1% (s)": seconds_text(r.settling_01pct_s),
                 "window-mean bias": bias_text(r.window_bias), "settled": "yes" if r.settled else "no",
                 "flag": r.flag} for r, p_text in zip(table_.itertuples(), pressures)]
        sec.add(table(rows, left=("flag",), marked=("settled",)))
        short = int((table_["flag"] == "short hold").sum())
        worst = float(np.max(np.abs(table_["window_bias"])))
        sec.add(Text(f"{short} of {len(table_)} steps had a short hold." if short else
                     f"Every step settled within its hold (largest window-mean bias {percent(worst)}).",
                     flag="warning:" if short else ""))
        data[name] = table_.replace({np.nan: None}).to_dict("records")
        models[name] = model
    c.data["transient"] = {"Phi": float(c.fit["Phi"]), "E_s_Pa": float(c.fit["E_s_Pa"]), "runs": data, "models": models}
    return sec


def run_model(c, name) -> dict:
    """The wall and gravity run ``name`` is modelled with: its prediction's (the effects ledger of its predict
    stage), else the fit's model (a rigid run that is only fitted)."""
    pred = getattr(c, "preds", {}).get(name)
    if pred is not None:
        o = pred.effects["ledgers"][0]["solve_options"]
        return {"wall": pred.summary["wall"], "gravity": o.get("gravity", "on") == "on"}
    m = (getattr(c, "fit_effects", None) or {}).get("model", {})
    return {"wall": m.get("wall", "rigid"), "gravity": bool(m.get("gravity", True))}


def hold_results(c, name):
    """``(hold_check table, (t, q), model)`` of run ``name`` at the fitted values on its model (computed once
    per campaign and kept on it), or the reason there is none (a string)."""
    from beadflow.errors import BeadflowError
    from beadflow.lab.scene import Scene

    cache = c.__dict__.setdefault("_holds", {})
    if name not in cache:
        ing = c.ingests[name]
        model = run_model(c, name)
        try:
            scene = Scene.load(ing.dir / "run.toml")
            steps = ing.steps[np.isfinite(ing.steps["p_inlet_Pa"].to_numpy(float))]
            table_, flow = run_holds(scene, steps, float(c.fit["E_s_Pa"]), float(c.fit["Phi"]), **model)
            cache[name] = (table_, flow, model)
        except BeadflowError as exc:
            cache[name] = str(exc)
    return cache[name]

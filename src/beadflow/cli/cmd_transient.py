"""``beadflow transient``: a step (or a pressure history) of the time-dependent reduced model, dimensionless or
in lab units for a scene."""
from __future__ import annotations

import json
import math
from pathlib import Path


from beadflow.cli import Argument, Option, command, echo
from beadflow.errors import InputError

WALLS = ("rigid", "membrane", "coupled")
#: Bounds of the dimensionless inputs (a value beyond them is a wrong unit or a typo, not a load).
MAX_P = 1e4
MAX_CELLS = 2048
#: Rows of a protocol CSV, at most (a 10 Hz log of 5.5 hours).
MAX_PROTOCOL_ROWS = 200_000
HELP = (
    "Time-dependent model: a step from the steady state at P0 to P at t = 0 (or a pressure history).\n\n"
    "With a SCENE (a run folder, run.toml or scene file) the step is the controller's, in lab units: "
    "beadflow transient SCENE --E-s '8 kPa' --Phi 0.25 --from '50 mbar' --to '100 mbar' (or --fit FIT_DIR for "
    "Phi and E_s) answers in seconds and mL/min, held until it settles unless --hold is given. Without a "
    "SCENE the inputs are the model's groups (--P0, --P, --L, --S, --T, --Phi) and time is in mu l0^2/(k_bar E_s). "
    "With a SCENE, --protocol FILE is a step list (set point in mbar <TAB> hold in s per line, as `beadflow protocol "
    "--out` writes steps.txt) run from the steady state at --from."
)


def read_protocol_csv(path: Path):
    """``(t, P)`` from a CSV with a header naming columns ``t`` and ``P`` (dimensionless); errors name the line.

    At most :data:`MAX_PROTOCOL_ROWS` rows; times finite and not decreasing, pressures finite in
    ``[0, MAX_P]``; a file that is not text is refused.
    """
    import csv

    from beadflow.fileio import read_text

    path = Path(path)
    text = read_text(path, "a protocol CSV", "the protocol is not a text CSV (binary or not UTF-8); need a header "
                     "'t,P' and rows of numbers")
    lines = text.splitlines()
    if len(lines) - 1 > MAX_PROTOCOL_ROWS:
        raise InputError(f"the protocol has {len(lines) - 1} rows; at most {MAX_PROTOCOL_ROWS} are taken (resample "
                         "the log, e.g. to 1 Hz)", path=path)
    rows = list(csv.reader(lines))
    if not rows:
        raise InputError("the protocol file is empty; need a header 't,P' and rows of numbers", path=path)
    header = [h.strip() for h in rows[0]]
    if "t" not in header or "P" not in header:
        raise InputError(f"the header must name columns 't' and 'P', got {','.join(header)[:80]!r}", path=path, line=1)
    it, ip = header.index("t"), header.index("P")
    t, P = [], []
    for n, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        try:
            tn, pn = float(row[it]), float(row[ip])
        except (ValueError, IndexError):
            raise InputError(f"expected numbers in columns t and P, got {','.join(row)[:80]!r}", path=path,
                             line=n) from None
        if not (math.isfinite(tn) and math.isfinite(pn)):
            raise InputError("t and P must be finite numbers", path=path, line=n)
        if t and tn < t[-1]:
            raise InputError(f"time goes backwards ({tn:g} after {t[-1]:g})", path=path, line=n)
        if not 0 <= pn <= MAX_P:
            raise InputError(f"P = {pn:g} is outside [0, {MAX_P:g}] (P is the inlet pressure over E_s)", path=path, line=n)
        t.append(tn)
        P.append(pn)
    if len(t) < 2:
        raise InputError("the protocol needs at least two rows (t, P)", path=path)
    return t, P


def _parse_times(text: str):
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--times must be comma-separated numbers, got {text[:80]!r}") from None
    if not vals:
        raise InputError("--times is empty")
    if len(vals) > 100_000:
        raise InputError(f"--times: {len(vals)} times; at most 100000")
    if not all(math.isfinite(v) for v in vals):
        raise InputError("--times must be finite")
    if any(b <= a for a, b in zip(vals, vals[1:])) or vals[0] < 0:
        raise InputError("--times must be increasing and >= 0")
    return vals


def _check_range(name: str, value, low: float, high: float, *, open_low: bool = False):
    if value is None:
        return
    ok = math.isfinite(value) and (value > low if open_low else value >= low) and value <= high
    if not ok:
        raise InputError(f"{name} {value:g} is out of range; need {low:g} {'<' if open_low else '<='} {name} <= {high:g}")


@command("transient", help=HELP)
def transient_cmd(
    scene_path: Path = Argument(None, metavar="SCENE", help="A run folder, its run.toml or a scene file: "
                                      "answer in lab units (seconds, mL/min)."),
    fit_dir: Path = Option(None, "--fit", help="With SCENE: Phi and E_s from this fit folder."),
    E_s: str = Option(None, "--E-s", help="With SCENE: skeleton modulus with units, e.g. '8 kPa'."),
    p_from: str = Option("0 mbar", "--from", help="With SCENE: controller set point before the step, with units."),
    p_to: str = Option(None, "--to", help="With SCENE: controller set point from t = 0 on, with units."),
    hold: str = Option(None, "--hold", help="With SCENE: length of the run, with units (default: until the "
                             "outflow has settled to 0.1%)."),
    P0: float = Option(None, "--P0", help="Pressure of the initial steady state, P*/E_s (default 0: rest; "
                             "with --protocol, its first pressure)."),
    P: float = Option(None, "--P", help="Pressure from t = 0 on (required unless --protocol)."),
    L: float = Option(0.0, "--L", help="Gravity group rho g l0 / E_s."),
    S: float = Option(None, "--S", help="Membrane/skeleton stiffness ratio; not needed for --wall rigid."),
    T: float = Option(1e-4, "--T", help="Bending parameter."),
    Phi: float = Option(None, "--Phi", help="Reference porosity, 0 < Phi < 1 (default 0.05 without SCENE; "
                              "required with SCENE unless --fit)."),
    wall: str = Option(None, "--wall", help="Wall model: rigid, membrane or coupled (quasi-static); default "
                             "membrane, or with SCENE the wall beadflow predict would use."),
    times: str = Option(None, "--times", help="Output times t1,t2,... (dimensionless, units mu l0^2/(k_bar E_s); "
                              "with SCENE in seconds); the last one ends the run."),
    t_end: float = Option(None, "--t-end", help="End of the hold (default: 3 ln(2000)/(pi^2 D), about three "
                                "0.1% settling times of a small step)."),
    protocol: Path = Option(None, "--protocol", help="CSV with columns t,P: a pressure history (a measured log is "
                                  "simplified to tolerance 1e-3 of its range); starts from the steady state at --P0 "
                                  "if given, else at its first pressure. With SCENE: a step list, set point (mbar) "
                                  "and hold (s) per line."),
    cells: int = Option(256, "--cells", help=f"Finite-volume cells (faces at Chebyshev nodes), 16 to {MAX_CELLS}."),
    rtol: float = Option(1e-6, "--rtol", help="Relative tolerance of the time integration."),
    no_estimate: bool = Option(False, "--no-estimate", help="Skip the half-resolution rerun that estimates the error."),
    as_json: bool = Option(False, "--json", help="Print one JSON object."),
    out: Path = Option(None, "--out", help="Write histories.csv, profiles.csv, holds.csv, transient.json and transient.png here."),
):
    """Integrate, print the flows, the settling times and the error estimate."""
    from beadflow.cli.cmd_fit import live_bar
    from beadflow.errors import OptionError

    if wall is not None and wall not in WALLS:
        raise OptionError("--wall", wall, WALLS)
    if not 16 <= cells <= MAX_CELLS:
        raise InputError(f"--cells {cells}: need 16 to {MAX_CELLS}")
    if Phi is not None and not 0 < Phi < 1:
        raise InputError(f"--Phi {Phi:g}: need 0 < Phi < 1")
    if scene_path is not None:
        lab = _lab_step(scene_path, fit_dir, E_s, Phi, p_from, p_to, hold, wall, times, cells, rtol, no_estimate,
                        dict(P0=P0, P=P, S=S, protocol=protocol, t_end=t_end), live_bar)
        if out is not None:
            _write_outputs(lab.result, out, lab=lab)
        if as_json:
            echo(json.dumps(lab.to_dict(), allow_nan=False))
        else:
            echo(lab.summary())
            if out is not None:
                echo(f"outputs written to {out}")
        return
    for name, v in (("--fit", fit_dir), ("--E-s", E_s), ("--to", p_to), ("--hold", hold)):
        if v is not None:
            raise InputError(f"{name} needs a SCENE (lab units); without one give the groups --P, --S, --Phi ...")
    r, proto = _dimensionless(P0, P, L, S, T, 0.05 if Phi is None else Phi, wall or "membrane", times, t_end, protocol,
                              cells, rtol, no_estimate, live_bar)
    if out is not None:
        _write_outputs(r, out)
    if as_json:
        echo(json.dumps(_json(r, proto), allow_nan=False))
    else:
        echo(r.summary())
        if out is not None:
            echo(f"outputs written to {out}")


def _dimensionless(P0, P, L, S, T, Phi, wall, times, t_end, protocol, cells, rtol, no_estimate, live_bar):
    import numpy as np

    from beadflow.model import transient as tr

    for name, v in (("--P0", P0), ("--P", P), ("--L", L)):
        _check_range(name, v, 0.0, MAX_P)
    _check_range("--S", S, 0.0, 1e12, open_low=True)
    _check_range("--T", T, 0.0, 1.0, open_low=True)
    out_times = _parse_times(times) if times is not None else None
    t_max = 1e6 * tr.relaxation_time(Phi)
    _check_range("--t-end", t_end, 0.0, t_max, open_low=True)
    if out_times is not None and out_times[-1] > t_max:
        raise InputError(f"--times goes beyond {t_max:.3g} (a million relaxation times)")
    if protocol is not None:
        if P is not None:
            raise InputError("give either --P (a step) or --protocol (a history), not both")
        t_s, P_s = read_protocol_csv(protocol)
        if t_s[-1] - t_s[0] > t_max:
            raise InputError(f"the protocol lasts {t_s[-1] - t_s[0]:.3g}, beyond a million relaxation times ({t_max:.3g})",
                             path=protocol)
        proto = tr.Protocol.from_samples(t_s, P_s, P0=P0)
    else:
        if P is None:
            raise InputError("--P is required (the pressure after the step), or give --protocol")
        end = t_end if t_end is not None else (out_times[-1] if out_times else 3.0 * np.log(2000.0) * tr.relaxation_time(Phi))
        proto = tr.Protocol.step(0.0 if P0 is None else P0, P, end)
    if out_times is not None and out_times[-1] > proto.t_end * (1 + 1e-12):
        raise InputError(f"--times goes beyond the end of the run ({proto.t_end:g})")
    with live_bar("integrating", "segments") as progress:
        r = tr.simulate(proto, L=L, S=S, T=T, Phi=Phi, wall=wall, times=out_times, rtol=rtol, cells=cells,
                        error_estimate=not no_estimate, progress=progress)
    return r, proto


def _lab_step(scene_path, fit_dir, E_s, Phi, p_from, p_to, hold, wall, times, cells, rtol, no_estimate, groups,
              live_bar):
    from beadflow.cli.cmd_protocol import model_inputs, predict_wall
    from beadflow.lab.protocol import inlet_pressure, lab_step, load_scene
    from beadflow.units import to_si

    from beadflow.lab.protocol import lab_steps, read_step_list

    given = [n for n, v in (("--P0", groups["P0"]), ("--P", groups["P"]), ("--S", groups["S"]),
                            ("--t-end", groups["t_end"])) if v is not None]
    if given:
        raise InputError(f"{', '.join(given)}: with a SCENE give --from/--to (set points with units) and --hold, "
                         "or --protocol (a step list)")
    steps = None
    if groups["protocol"] is not None:
        if p_to is not None or hold is not None or times is not None:
            raise InputError("--protocol (a step list: set point <TAB> hold per line) replaces --to, --hold and "
                             "--times; give one or the other")
        steps = read_step_list(groups["protocol"])
    elif p_to is None:
        raise InputError("--to is required with a SCENE (the set point after the step, e.g. '100 mbar'), or "
                         "--protocol (a step list)")
    scene, _, _ = load_scene(scene_path)
    E, phi, _, fit = model_inputs(fit_dir, E_s, Phi)
    a = to_si(p_from, "[pressure]", key="--from")
    points = [("--from", a)] + ([("--to", to_si(p_to, "[pressure]", key="--to"))] if steps is None else
                                [(f"step {k} of --protocol", p) for k, (p, _) in enumerate(steps, 1)])
    for name, p in points:
        if not (math.isfinite(p) and 0 <= p <= MAX_P * E):
            raise InputError(f"{name} must be a set point from 0 to {MAX_P * E / 1e5:g} bar, got {p:g} Pa")
    out_times = _parse_times(times) if times is not None else None
    if wall is None:
        wall = predict_wall(scene, inlet_pressure(scene, [p for _, p in points]), E, phi, fit)
    with live_bar("integrating", "segments") as progress:
        if steps is not None:
            return lab_steps(scene, E, phi, steps, p_from=a, wall=wall, cells=cells, rtol=rtol,
                             error_estimate=not no_estimate, progress=progress)
        return lab_step(scene, E, phi, a, points[1][1], wall=wall, hold=hold, times_s=out_times, cells=cells,
                        rtol=rtol, error_estimate=not no_estimate, progress=progress)


def _json(r, proto) -> dict:
    import numpy as np

    last = r.holds[-1] if r.holds else None
    fin = lambda v: None if v is None or not np.isfinite(v) else float(v)
    return dict(
        t=r.t.tolist(), Q_out=r.Q_out.tolist(), Q_in=r.Q_in.tolist(),
        Q_steady=fin(last["Q_steady"]) if last else None,
        settling_time={k: fin(v) for k, v in (last["settling_time"].items() if last else [("1%", None), ("0.1%", None)])},
        length_change=r.length_change.tolist(), estimated_rel_error=fin(r.estimated_rel_error),
        elapsed_s=r.elapsed_s, status=r.status, wall=r.wall, P0=proto.P0, cells=r.cells,
        holds=[{k: (fin(v) if isinstance(v, float) else ({kk: fin(vv) if isinstance(vv, float) else vv for kk, vv in v.items()}
                                                       if isinstance(v, dict) else v)) for k, v in h.items()} for h in r.holds],
    )


def _write_outputs(r, out: Path, lab=None):
    from beadflow.fileio import atomic_dir, write_json, write_text
    from beadflow.plotting import save_figure
    from beadflow.report import transient as rep

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError("--out must be a folder", path=out)
    with atomic_dir(out) as tmp:
        write_text(tmp / "histories.csv", rep.history_frame(r).to_csv(index=False, float_format="%.17g"))
        write_text(tmp / "profiles.csv", rep.profile_frame(r).to_csv(index=False, float_format="%.17g"))
        write_text(tmp / "holds.csv", rep.holds_frame(r).to_csv(index=False, float_format="%.17g"))
        d = r.to_dict()
        d.pop("elapsed_s")  # reruns stay byte-identical
        if lab is not None:
            write_text(tmp / "histories_lab.csv", lab.history_frame().to_csv(index=False, float_format="%.17g"))
            d = {"lab": lab.to_dict(), "dimensionless": d}
            fig = _lab_figure(rep, lab)
        else:
            fig = rep.figure(r)
        write_json(tmp / "transient.json", d)
        save_figure(fig, tmp / "transient.png")


def _lab_figure(rep, lab):
    """The transient figure in seconds and mL/min, titled with the scene and the step (run text escaped)."""
    import numpy as np

    since = "the step" if len(lab.set_points_Pa) == 2 else "the first step"
    fig = rep.figure(lab.scaled(), time_label=f"time since {since} (s)", flow_label="flow (mL/min)")
    legend = fig.axes[1].get_legend()
    for t in legend.get_texts() if legend is not None else ():
        t.set_text(f"{t.get_text()} s")
    mbar = [p / 100.0 for p in lab.set_points_Pa]
    steps = f"{mbar[0]:g} -> {mbar[1]:g} mbar" if len(mbar) == 2 else f"{len(mbar) - 1} steps from {mbar[0]:g} mbar"
    err = lab.result.estimated_rel_error
    title = (f"{lab.scene_id}: {steps}, wall {lab.result.wall}, E_s = {lab.E_s:g} Pa, Phi = {lab.Phi:g}; "
             f"est. rel. error {'not estimated' if not np.isfinite(err) else f'{err:.1g}'}")
    fig.suptitle(title.replace("$", r"\$"), fontsize=9)
    return fig

"""``beadflow transient``: a step (or a pressure history) of the time-dependent reduced model."""
from __future__ import annotations

import json
from pathlib import Path

from beadflow.cli import Option, command, echo
from beadflow.errors import InputError

WALLS = ("rigid", "membrane", "coupled")


def read_protocol_csv(path: Path):
    """``(t, P)`` from a CSV with a header naming columns ``t`` and ``P`` (dimensionless); errors name the line."""
    import csv

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read the protocol: {exc.strerror}", path=path) from None
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise InputError("the protocol file is empty; need a header 't,P' and rows of numbers", path=path)
    header = [h.strip() for h in rows[0]]
    if "t" not in header or "P" not in header:
        raise InputError(f"the header must name columns 't' and 'P', got {','.join(header)!r}", path=path, line=1)
    it, ip = header.index("t"), header.index("P")
    t, P = [], []
    for n, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        try:
            t.append(float(row[it]))
            P.append(float(row[ip]))
        except (ValueError, IndexError):
            raise InputError(f"expected numbers in columns t and P, got {','.join(row)!r}", path=path, line=n) from None
    if len(t) < 2:
        raise InputError("the protocol needs at least two rows (t, P)", path=path)
    return t, P


def _parse_times(text: str):
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--times must be comma-separated numbers, got {text!r}") from None
    if not vals:
        raise InputError("--times is empty")
    if any(b <= a for a, b in zip(vals, vals[1:])) or vals[0] < 0:
        raise InputError("--times must be increasing and >= 0")
    return vals


@command("transient", help="Time-dependent model: a step from the steady state at P0 to P at t = 0 (or a pressure history).")
def transient_cmd(
    P0: float = Option(None, "--P0", help="Pressure of the initial steady state, P*/E_s (default 0: rest; "
                       "with --protocol, its first pressure)."),
    P: float = Option(None, "--P", help="Pressure from t = 0 on (required unless --protocol)."),
    L: float = Option(0.0, "--L", help="Gravity group rho g l0 / E_s."),
    S: float = Option(None, "--S", help="Membrane/skeleton stiffness ratio; not needed for --wall rigid."),
    T: float = Option(1e-4, "--T", help="Bending parameter."),
    Phi: float = Option(0.05, "--Phi", help="Reference porosity, 0 < Phi < 1."),
    wall: str = Option("membrane", "--wall", help="Wall model: rigid, membrane or coupled (quasi-static)."),
    times: str = Option(None, "--times", help="Output times t1,t2,... (dimensionless, units mu l0^2/(k_bar E_s)); "
                        "the last one ends the run."),
    t_end: float = Option(None, "--t-end", help="End of the hold (default: 3 ln(2000)/(pi^2 D), about three "
                          "0.1% settling times of a small step)."),
    protocol: Path = Option(None, "--protocol", help="CSV with columns t,P: a pressure history (a measured log is "
                            "simplified to tolerance 1e-3 of its range); starts from the steady state at --P0 "
                            "if given, else at its first pressure."),
    cells: int = Option(256, "--cells", help="Finite-volume cells (faces at Chebyshev nodes)."),
    rtol: float = Option(1e-6, "--rtol", help="Relative tolerance of the time integration."),
    no_estimate: bool = Option(False, "--no-estimate", help="Skip the half-resolution rerun that estimates the error."),
    as_json: bool = Option(False, "--json", help="Print one JSON object."),
    out: Path = Option(None, "--out", help="Write histories.csv, profiles.csv, holds.csv, transient.json and transient.png here."),
):
    """Integrate, print the flows, the settling times and the error estimate."""
    import numpy as np

    from beadflow.errors import OptionError
    from beadflow.model import transient as tr

    if wall not in WALLS:
        raise OptionError("--wall", wall, WALLS)
    out_times = _parse_times(times) if times is not None else None
    if protocol is not None:
        if P is not None:
            raise InputError("give either --P (a step) or --protocol (a history), not both")
        t_s, P_s = read_protocol_csv(protocol)
        proto = tr.Protocol.from_samples(t_s, P_s, P0=P0)
    else:
        if P is None:
            raise InputError("--P is required (the pressure after the step), or give --protocol")
        end = t_end if t_end is not None else (out_times[-1] if out_times else 3.0 * np.log(2000.0) * tr.relaxation_time(Phi))
        proto = tr.Protocol.step(0.0 if P0 is None else P0, P, end)
    if out_times is not None and out_times[-1] > proto.t_end * (1 + 1e-12):
        raise InputError(f"--times goes beyond the end of the run ({proto.t_end:g})")

    def run(progress=None):
        return tr.simulate(proto, L=L, S=S, T=T, Phi=Phi, wall=wall, times=out_times, rtol=rtol, cells=cells,
                           error_estimate=not no_estimate, progress=progress)

    nseg = len(proto.segments())
    if nseg > 3 and not as_json:
        from rich.console import Console
        from rich.progress import Progress

        with Progress(transient=True, console=Console(stderr=True)) as bar:
            task = bar.add_task("integrating", total=nseg)
            r = run(lambda k, n: bar.update(task, completed=k))
    else:
        r = run()
    if out is not None:
        _write_outputs(r, out)
    if as_json:
        last = r.holds[-1] if r.holds else None
        fin = lambda v: None if v is None or not np.isfinite(v) else float(v)
        d = dict(
            t=r.t.tolist(), Q_out=r.Q_out.tolist(), Q_in=r.Q_in.tolist(),
            Q_steady=fin(last["Q_steady"]) if last else None,
            settling_time={k: fin(v) for k, v in (last["settling_time"].items() if last else [("1%", None), ("0.1%", None)])},
            length_change=r.length_change.tolist(), estimated_rel_error=fin(r.estimated_rel_error),
            elapsed_s=r.elapsed_s, status=r.status, wall=r.wall, P0=proto.P0, cells=r.cells,
            holds=[{k: (fin(v) if isinstance(v, float) else ({kk: fin(vv) if isinstance(vv, float) else vv for kk, vv in v.items()}
                                                           if isinstance(v, dict) else v)) for k, v in h.items()} for h in r.holds],
        )
        echo(json.dumps(d, allow_nan=False))
    else:
        echo(r.summary())
        if out is not None:
            echo(f"outputs written to {out}")


def _write_outputs(r, out: Path):
    from beadflow.fileio import write_json, write_text
    from beadflow.plotting import save_figure
    from beadflow.report import transient as rep

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError("--out must be a folder", path=out)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "histories.csv", rep.history_frame(r).to_csv(index=False, float_format="%.17g"))
    write_text(out / "profiles.csv", rep.profile_frame(r).to_csv(index=False, float_format="%.17g"))
    write_text(out / "holds.csv", rep.holds_frame(r).to_csv(index=False, float_format="%.17g"))
    d = r.to_dict()
    d.pop("elapsed_s")  # reruns stay byte-identical
    write_json(out / "transient.json", d)
    save_figure(rep.figure(r), out / "transient.png")

"""``beadflow protocol SCENE``: the hold each pressure step needs, from the time-dependent model."""
from __future__ import annotations

import json
from pathlib import Path


from beadflow.cli import Argument, Option, command, echo

HELP = ("Hold time each step needs to settle to a target steadiness (default 0.1%), and the step list to paste "
        "into the controller.\n\n"
        "SCENE is a run folder (its pressure log gives the set points), a run.toml, or a scene file with a "
        "[simulate] table (its ladder gives them); --set-points overrides both. Phi and E_s come from --fit "
        "FIT_DIR or from --Phi and --E-s. Each step is integrated from the steady state at the previous set point "
        "until its outflow has settled (up to --max-hold), on the wall beadflow predict would use.")


def model_inputs(fit_dir, E_s, Phi, *, key: str = "--E-s"):
    """``(E_s in Pa, Phi, where from, the fit or None)`` from ``--fit`` or from ``--E-s``/``--Phi`` (both required without a fit)."""
    from beadflow.errors import InputError
    from beadflow.units import to_si

    if fit_dir is not None:
        if E_s is not None or Phi is not None:
            raise InputError("give either --fit or --E-s/--Phi, not both")
        from beadflow.fit.result import RigidFit

        fit = RigidFit.load(fit_dir)
        return float(fit.E_s), float(fit.Phi), f"fit {fit_dir}", fit
    if E_s is None or Phi is None:
        missing = " and ".join(n for n, v in (("--E-s", E_s), ("--Phi", Phi)) if v is None)
        raise InputError(f"{missing} needed (from a fit or a prior), or --fit FIT_DIR")
    E = to_si(E_s, "[pressure]", key=key)
    if not (0 < E < float("inf")):
        raise InputError(f"--E-s must be positive and finite, got {E_s!r}")
    if not 0 < Phi < 1:
        raise InputError(f"--Phi {Phi:g}: need 0 < Phi < 1")
    return E, float(Phi), "given", None


def predict_wall(scene, p_inlet, E_s, Phi, fit=None) -> str:
    """The wall ``beadflow predict`` would use for this scene at these inlet pressures, ``E_s`` and ``Phi``."""
    from beadflow.fit.flow import RunConstants, model_wall
    from beadflow.fit.predict import auto_wall

    if scene.wall == "flexible":
        return auto_wall(RunConstants.from_scene(scene, "membrane"), p_inlet, Phi, E_s)
    return model_wall(scene, fit.settings.wall if fit is not None else "auto")


@command("protocol", help=HELP)
def protocol_cmd(
    scene_path: Path = Argument(..., metavar="SCENE", help="A run folder, its run.toml, or a scene file with [simulate]."),
    fit_dir: Path = Option(None, "--fit", help="Take Phi and E_s from this fit folder (beadflow fit's output)."),
    E_s: str = Option(None, "--E-s", help="Skeleton modulus with units, e.g. '25 kPa' (without --fit)."),
    Phi: float = Option(None, "--Phi", help="Reference porosity, 0 < Phi < 1 (without --fit)."),
    target: float = Option(0.1, "--target", help="Steadiness target in percent of the step's final flow, 0.01 to 10."),
    set_points: str = Option(None, "--set-points", help="Controller set points, comma-separated, with units "
                                   "(e.g. '20 mbar,40 mbar'); default: the scene's ladder or the run's log."),
    margin: float = Option(1.25, "--margin", help="Safety factor on the settling time, 1 to 10."),
    wall: str = Option("auto", "--wall", help="auto (the wall predict would use), rigid, membrane or coupled."),
    max_hold: str = Option(None, "--max-hold", help="Bound on each step's integration, with units "
                                 "(default 1000 small-step relaxation times)."),
    cells: int = Option(96, "--cells", help="Finite-volume cells of the model, 16 to 1024."),
    unit: str = Option("mbar", "--unit", help="Pressure unit of the controller's set points in the step list."),
    as_json: bool = Option(False, "--json", help="Print one JSON object (strict: no NaN or infinity)."),
    steps_only: bool = Option(False, "--steps-only", help="Print only the step list: 'set point<TAB>hold' lines."),
    out: Path = Option(None, "--out", help="Write protocol.csv, protocol.json and steps.txt (the step list) here."),
):
    """Run the model through the steps and print the settling time and suggested hold of each."""
    from beadflow.cli.cmd_fit import live_bar
    from beadflow.errors import InputError, OptionError
    from beadflow.lab.protocol import MAX_STEPS, controller_lines, inlet_pressure, load_scene, plan
    from beadflow.units import to_si, unit_factor_to_si

    if wall not in ("auto", "rigid", "membrane", "coupled"):
        raise OptionError("--wall", wall, ("auto", "rigid", "membrane", "coupled"))
    if not (0.01 <= target <= 10):
        raise InputError(f"--target must be a percentage from 0.01 to 10, got {target:g}")
    if not (1.0 <= margin <= 10.0):
        raise InputError(f"--margin is a safety factor on the settling time, 1 to 10; got {margin:g}")
    if not (16 <= cells <= 1024):
        raise InputError(f"--cells {cells}: need 16 to 1024")
    unit_factor_to_si(unit, "[pressure]", key="--unit")
    scene, sp, source = load_scene(scene_path)
    if set_points is not None:
        parts = [x.strip() for x in set_points.split(",") if x.strip()]
        if len(parts) > MAX_STEPS:
            raise InputError(f"--set-points: {len(parts)} set points; a plan takes at most {MAX_STEPS}")
        sp, source = [to_si(x, "[pressure]", key="--set-points") for x in parts], "--set-points"
    if sp is None:
        raise InputError(f"no set points: {scene_path} has no [simulate] ladder and no pressure log; give --set-points",
                         path=scene_path)
    E, phi, origin, fit = model_inputs(fit_dir, E_s, Phi)
    if wall == "auto":
        wall = predict_wall(scene, inlet_pressure(scene, sp), E, phi, fit)
    with live_bar("settling each step", "steps") as progress:
        d = plan(scene, E, phi, sp, wall=wall, target=target / 100.0, margin=margin, cells=cells, max_hold=max_hold,
                 progress=progress)
    d.update(set_points_from=source, values_from=origin, controller_unit=unit)
    lines = controller_lines(d, unit=unit)
    if out is not None:
        _write(d, lines, unit, out)
    if as_json:
        echo(json.dumps(d, allow_nan=False))
        return
    if steps_only:
        echo("\n".join(lines))
        return
    echo(f"{scene.run_id}: wall {d['wall']}, E_s = {E:g} Pa, Phi = {phi:g} ({origin}); set points from {source}")
    echo(f"each step integrated from the steady state at the previous one until its outflow stays within "
               f"{target:g}% of its final flow (bound {d['bound_s']:.4g} s per step); ingest drops "
               f"{scene.settle:g} s after a step and averages >= {d['window_s']:g} s")
    echo(f"{'step':>4} {'set point [' + unit + ']':>17} {'settling [s]':>13} {'hold [s]':>9} "
               f"{'flow [mL/min]':>14}  settle covers it")
    f = unit_factor_to_si(unit, "[pressure]")
    for k, s in enumerate(d["steps"], start=1):
        ok = "yes" if s["settle_ok"] else f"NO (settle >= {s['settle_needed_s']:.0f} s)"
        echo(f"{k:>4} {s['set_point_Pa'] / f:>17.6g} {s['settling_s']:>13.3g} {s['hold_s']:>9.0f} "
                   f"{s['q_steady_mL_per_min']:>14.4g}  {ok}")
    echo(f"suggested protocol: {len(lines)} steps, {d['total_s']:.0f} s in all; "
               f"step list for the controller (set point [{unit}] <TAB> hold [s]):")
    echo("\n".join(lines))
    if out is not None:
        echo(f"outputs written to {out}")


def _write(d, lines, unit, out: Path):
    from beadflow.fileio import atomic_dir, write_json, write_text
    from beadflow.lab.protocol import plan_frame
    from beadflow.serialize import csv_text

    with atomic_dir(out) as tmp:
        write_text(tmp / "protocol.csv", csv_text(plan_frame(d)))
        write_json(tmp / "protocol.json", d)
        write_text(tmp / "steps.txt", "\n".join(lines) + "\n")

"""``beadflow protocol SCENE``: the hold each pressure step needs, from the time-dependent model."""
from __future__ import annotations

import json
from pathlib import Path

from beadflow.cli import Argument, Option, command, echo


@command("protocol", help="Hold time each step needs to settle to a target steadiness (default 0.1%), and a suggested step list.")
def protocol_cmd(
    scene_path: Path = Argument(..., metavar="SCENE", help="A run.toml (or its folder)."),
    E_s: str = Option("25 kPa", "--E-s", help="Skeleton modulus (with units), from a fit or a prior."),
    Phi: float = Option(0.15, "--Phi", help="Reference porosity (from a fit or a prior)."),
    target: float = Option(0.1, "--target", help="Steadiness target in percent of the steady flow."),
    set_points: str = Option(None, "--set-points", help="Controller set points, comma-separated, with units "
                             "(e.g. '20 mbar,40 mbar'); default 18 geometric steps from 20 to 400 mbar."),
    margin: float = Option(1.25, "--margin", help="Safety factor on the settling time."),
    as_json: bool = Option(False, "--json", help="Print one JSON object."),
):
    """Run the model through the steps and print the settling time and suggested hold of each."""
    from beadflow.errors import InputError
    from beadflow.lab.protocol import plan
    from beadflow.lab.scene import Scene
    from beadflow.units import to_si

    path = scene_path / "run.toml" if scene_path.is_dir() else scene_path
    scene = Scene.load(path)
    E = to_si(E_s, "[pressure]", key="--E-s")
    if not (0 < target < 100):
        raise InputError(f"--target must be a percentage in (0, 100), got {target:g}")
    sp = None
    if set_points is not None:
        sp = [to_si(x.strip(), "[pressure]", key="--set-points") for x in set_points.split(",") if x.strip()]
    steps = plan(scene, E, Phi, sp, target=target / 100.0, margin=margin)
    total = sum(s["hold_s"] for s in steps)
    if as_json:
        echo(json.dumps(dict(scene=scene.run_id, E_s_Pa=E, Phi=Phi, target=target / 100.0, steps=steps,
                             total_s=total, settle_s=scene.settle, min_window_s=scene.min_window), allow_nan=False))
        return
    echo(f"{scene.run_id}: wall {scene.model_wall}, E_s = {E:g} Pa, Phi = {Phi:g}; settle to {target:g}% "
         f"(ingest drops {scene.settle:g} s after a step, averages >= {scene.min_window:g} s)")
    echo(f"{'set point [mbar]':>17} {'settling [s]':>13} {'hold [s]':>9}  settle covers it")
    for s in steps:
        echo(f"{s['set_point_Pa'] / 100.0:>17.4g} {s['settling_s']:>13.3g} {s['hold_s']:>9.0f}  {'yes' if s['settle_ok'] else 'NO'}")
    echo(f"suggested protocol: {len(steps)} steps, {total:.0f} s in all")

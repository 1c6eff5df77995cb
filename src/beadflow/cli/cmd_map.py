"""``beadflow map``: the regime map in the (P, S) or (L, S) plane, as figure and table.

The executor options defined here (:data:`EXECUTOR`, :data:`SCHEDULER`, :data:`WORKERS`) are shared by
``beadflow curves`` and ``beadflow figures``.
"""
from __future__ import annotations

from pathlib import Path

from beadflow.cli import Option, command, echo
from beadflow.cli.parsing import parse_floats, parse_pair
from beadflow.errors import OptionError

EXECUTOR = Option("process", "--executor",
                  help="Where the solves run: process (all local cores), serial (this process), or dask "
                       "(an existing dask.distributed cluster; needs --scheduler and the dask extra).")
SCHEDULER = Option(None, "--scheduler", metavar="ADDRESS",
                   help="Dask scheduler address for --executor dask, e.g. tcp://10.0.0.5:8786.")
WORKERS = Option(None, "--workers", help="Local worker processes (default: all cores); with dask, the "
                                         "number of chunks to plan for (default: the cluster's threads).")


def parse_pressure(text: str, name: str) -> float:
    """A number in Pa, or a pressure with units (``"25 kPa"``)."""
    from beadflow.units import to_si

    try:
        value = float(text)
    except ValueError:
        value = to_si(text, "[pressure]", key=name)
    if not value > 0:
        raise OptionError(name, text, message=f"{name}={text!r}; need a positive modulus")
    return value


@command("map", help="Regime map (Darcy, sub-Darcy, plateau, super-Darcy, no steady state) on a log-spaced grid in "
                     "the (P, S) plane at fixed L, or the (L, S) plane at fixed P; writes DIR/map.png, map.svg, "
                     "map.csv (one row per grid point, settings as '# key: value' header lines) and map.json.")
def map_cmd(
    out: Path = Option(..., "--out", "-o", help="Output folder for map.png, map.svg, map.csv, map.json."),
    plane: str = Option("P-S", "--plane", help="P-S: pressure against stiffness ratio at fixed L; L-S: "
                                               "gravity group against S at fixed P."),
    P: float = Option(None, "--P", help="Fixed P for --plane L-S (default 0); not allowed with P-S."),
    L: float = Option(None, "--L", help="Fixed L for --plane P-S (default 0); not allowed with L-S."),
    T: float = Option(1e-4, "--T", help="Bending parameter."),
    Phi: float = Option(0.05, "--Phi", help="Reference porosity, 0 < Phi < 1."),
    resolution: int = Option(100, "--resolution", "-n", help="Grid points per axis (at least 2)."),
    load_range: str = Option(None, "--range", metavar="LOW,HIGH",
                             help="Range of the vertical axis, P or L (default 1e-5,1e6)."),
    S_range: str = Option(None, "--S-range", metavar="LOW,HIGH", help="Range of S (default 1e-2,1e7)."),
    transects: str = Option(None, "--transects", metavar="S1,S2,...",
                            help="Flow-rate transects at these S: dashed lines on the map, Q curves in an inset."),
    mark_scene: Path = Option(None, "--mark-scene", metavar="RUN_DIR",
                              help="Mark a flexible lab run on the map (a raw run folder or an ingest output "
                                   "folder): its S and the P of each pressure step at --E-s."),
    E_s: str = Option(None, "--E-s", help="Skeleton Young's modulus for --mark-scene: Pa, or with units "
                                          "('25 kPa')."),
    wall: str = Option("membrane", "--wall", help="membrane (the paper's simplified wall) or coupled."),
    rtol: float = Option(1e-6, "--rtol", help="Solver accuracy (ample for the 0.1%/2.5% class thresholds)."),
    max_nodes: int = Option(256, "--max-nodes", help="Resolution cap per point; points that need more are "
                                                     "'not converged' (only on the edge of existence)."),
    executor: str = EXECUTOR,
    scheduler: str = SCHEDULER,
    workers: int = WORKERS,
):
    """Compute the map, draw it with its overlays and write the figure and the table."""
    from beadflow import maps as rm
    from beadflow.cli.parsing import check_out
    from beadflow.sweep import progress_bar

    check_out(out)

    rm.check_plane(plane, P, L)
    if resolution < 2:
        raise OptionError("resolution", resolution, message=f"--resolution {resolution}; need at least 2")
    kw = {}
    if load_range is not None:
        kw["load_range"] = parse_pair(load_range, "--range")
    if S_range is not None:
        kw["S_range"] = parse_pair(S_range, "--S-range")
    marks = []
    if mark_scene is not None:
        if E_s is None:
            raise OptionError("--E-s", None, message="--mark-scene needs --E-s (the skeleton modulus, e.g. 2.5e4)")
        marks.append(rm.scene_mark(mark_scene, parse_pressure(E_s, "--E-s"), plane))
    elif E_s is not None:
        raise OptionError("--E-s", E_s, message="--E-s is only used with --mark-scene")
    cuts = parse_floats(transects, "--transects")
    with progress_bar(resolution * (resolution + len(cuts)), f"map {plane}") as progress:
        m = rm.compute_map(plane, P=P, L=L, T=T, Phi=Phi, resolution=resolution, wall=wall, rtol=rtol,
                           max_nodes=max_nodes, transects=cuts, executor=executor, workers=workers,
                           scheduler=scheduler, progress=progress, **kw)
    paths = rm.write_map(m, out, marks=marks)
    counts = ", ".join(f"{k} {v}" for k, v in m.counts().items() if v)
    echo(f"{plane} map, {resolution} x {resolution} points in {m.result.elapsed_s:.3g} s: {counts}")
    echo("written: " + ", ".join(str(p) for p in paths.values()))

"""``beadflow map``: the regime map in the (P, S) or (L, S) plane, or over the power-law exponents (n, S) and
(n, m), as figure and table.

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
                     "the (P, S) plane at fixed L, or the (L, S) plane at fixed P; or over the exponents of the "
                     "power-law family (M = (4/9) phi^-n, k = phi^m): the (n, S) plane at fixed P, the (n, m) plane "
                     "at fixed P and S, with the rigid limit's type-1/type-2 boundary n = m. Writes DIR/map.png, "
                     "map.svg, map.csv (one row per grid point, settings as '# key: value' header lines) and map.json.")
def map_cmd(
    out: Path = Option(..., "--out", "-o", help="Output folder for map.png, map.svg, map.csv, map.json."),
    plane: str = Option("P-S", "--plane", help="P-S: pressure against stiffness ratio at fixed L; L-S: "
                                               "gravity group against S at fixed P; n-S: stiffness exponent n "
                                               "against S at fixed P; n-m: n against the permeability exponent m "
                                               "at fixed P and S."),
    P: float = Option(None, "--P", help="Fixed P for --plane L-S (default 0), n-S and n-m (default 100); not "
                                        "allowed with P-S."),
    L: float = Option(None, "--L", help="Fixed L for --plane P-S (default 0); not allowed with L-S."),
    T: float = Option(1e-4, "--T", help="Bending parameter."),
    Phi: float = Option(0.05, "--Phi", help="Reference porosity, 0 < Phi < 1."),
    resolution: int = Option(None, "--resolution", "-n", help="Grid points per axis (at least 2; default 100, "
                                                               "and 20 for n-S and n-m)."),
    S: float = Option(None, "--S", help="Fixed S for --plane n-m (default 1000)."),
    n_range: str = Option(None, "--n-range", metavar="LOW,HIGH", help="Range of n for n-S and n-m (default "
                                                                     "0.25,4.5; linear)."),
    m_range: str = Option(None, "--m-range", metavar="LOW,HIGH", help="Range of m for n-m (default 1,5; linear)."),
    permeability_law: str = Option(None, "--permeability-law", help="Permeability of the n-S plane: "
                                                                   "kozeny-carman (default) or power:m=<m>."),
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
    max_nodes: int = Option(512, "--max-nodes", help="Resolution cap per point; points that need more are "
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
    from beadflow.maps.exponents import EXPONENT_PLANES

    if plane not in rm.PLANES + EXPONENT_PLANES:
        raise OptionError("plane", plane, rm.PLANES + EXPONENT_PLANES)
    if plane in EXPONENT_PLANES:
        if load_range is not None or transects is not None or mark_scene is not None or E_s is not None:
            raise OptionError("plane", plane, message=f"--range, --transects, --mark-scene and --E-s are for the P-S "
                              f"and L-S planes, not {plane} (its axes: --n-range, --S-range or --m-range)")
        return exponent_map(out, plane, P, L, S, T, Phi, resolution, n_range, S_range, m_range, permeability_law,
                            wall, rtol, max_nodes, executor, scheduler, workers)
    for name, value in (("--S", S), ("--n-range", n_range), ("--m-range", m_range),
                        ("--permeability-law", permeability_law)):
        if value is not None:
            raise OptionError(name, value, message=f"{name} is for the n-S and n-m planes, not {plane}")
    resolution = 100 if resolution is None else resolution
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


def exponent_map(out, plane, P, L, S, T, Phi, resolution, n_range, S_range, m_range, permeability_law, wall, rtol,
                 max_nodes, executor, scheduler, workers):
    """The n-S or n-m map (:func:`beadflow.maps.exponents.compute_exponent_map`), drawn and written."""
    from beadflow.maps import exponents as ex
    from beadflow.maps.plot_exponents import plot_exponent_map
    from beadflow.maps.write_regime import write_map
    from beadflow.sweep import progress_bar

    kw = {}
    if n_range is not None:
        kw["n_range"] = parse_pair(n_range, "--n-range")
    if S_range is not None:
        kw["S_range"] = parse_pair(S_range, "--S-range")
    if m_range is not None:
        kw["m_range"] = parse_pair(m_range, "--m-range")
    res = ex.RESOLUTION if resolution is None else resolution
    total = res * res if isinstance(res, int) else res[0] * res[1]
    with progress_bar(total, f"map {plane}") as progress:
        m = ex.compute_exponent_map(plane, P=ex.P_DEFAULT if P is None else P, L=0.0 if L is None else L, S=S, T=T,
                                    Phi=Phi, resolution=res, permeability_law=permeability_law, wall=wall, rtol=rtol,
                                    max_nodes=max_nodes, executor=executor, workers=workers, scheduler=scheduler,
                                    progress=progress, **kw)
    paths = write_map(m, out, figure=plot_exponent_map(m))
    counts = ", ".join(f"{k} {v}" for k, v in m.counts().items() if v)
    nn, nx = m.shape
    echo(f"{plane} map, {nn} x {nx} points in {m.result.elapsed_s:.3g} s: {counts}")
    echo("written: " + ", ".join(str(p) for p in paths.values()))

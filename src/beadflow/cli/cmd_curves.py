"""``beadflow curves``: the flow-rate families of the paper's results figures."""
from __future__ import annotations

from pathlib import Path

from beadflow.cli import Option, command, echo
from beadflow.cli.cmd_map import EXECUTOR, SCHEDULER, WORKERS
from beadflow.errors import OptionError
from beadflow.model.options import OPTIONS, Options


@command("curves", help="Flow rate against pressure for several S (Darcy line, Hewitt's plateau, asymptotic formula; "
                        "curves stop where max strain > 0.2), the P/S collapse, P against L/2 and the T dependence, "
                        "soft walls, and the distance to the plateau; writes flow-rates.png, soft-wall.png, "
                        "plateau-error.png and curves.csv into DIR.")
def curves_cmd(
    out: Path = Option(..., "--out", "-o", help="Output folder."),
    T: float = Option(1e-4, "--T", help="Bending parameter of the main curves."),
    T_small: float = Option(1e-7, "--T-small", help="The small T compared with it (dotted in panel c)."),
    Phi: float = Option(0.05, "--Phi", help="Reference porosity."),
    points: int = Option(80, "--points", help="Points per curve (at least 10)."),
    executor: str = EXECUTOR,
    scheduler: str = SCHEDULER,
    workers: int = WORKERS,
    elastic_law: str = Option("mackenzie", "--elastic-law", help="Stiffness law: " + ", ".join(OPTIONS["elastic_law"][1]) + "."),
    permeability_law: str = Option("kozeny-carman", "--permeability-law",
                                   help="Permeability law: " + ", ".join(OPTIONS["permeability_law"][1]) + "."),
):
    """Compute the families and write the figures and the table."""
    from beadflow import maps as curves
    from beadflow.cli.parsing import check_out
    from beadflow.sweep import progress_bar

    check_out(out)
    Options(elastic_law=elastic_law, permeability_law=permeability_law)  # a bad spelling: one line, before any work

    if points < 10:
        raise OptionError("points", points, message=f"--points {points}; need at least 10")
    with progress_bar(curves.curve_points(points), "curves") as progress:
        paths = curves.write_curves(out, T=T, T_small=T_small, Phi=Phi, n=points, executor=executor,
                                    workers=workers, scheduler=scheduler, progress=progress, elastic_law=elastic_law,
                                    permeability_law=permeability_law)
    echo("written: " + ", ".join(str(p) for p in paths.values()))

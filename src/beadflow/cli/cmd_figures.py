"""``beadflow figures``: regenerate the figure gallery and its README."""
from __future__ import annotations

from pathlib import Path

from beadflow.cli import Option, command, echo
from beadflow.cli.cmd_map import EXECUTOR, SCHEDULER, WORKERS
from beadflow.errors import OptionError


@command("figures", help="Regenerate the paper's model figures (deformation and profiles, flow-rate families, soft "
                         "walls, regime maps, coupled against simplified wall, convergence, distance to the plateau) "
                         "into DIR, with a README.md that shows each one with its caption and the command that made it.")
def figures_cmd(
    out: Path = Option(Path("docs/figures"), "--out", "-o", help="Output folder (default docs/figures)."),
    resolution: int = Option(200, "--resolution", "-n", help="Grid points per axis of the regime maps (>= 2)."),
    points: int = Option(80, "--points", help="Points per flow-rate curve (at least 10)."),
    quick: bool = Option(False, "--quick", help="Short convergence ladders: with a small --resolution and "
                                                "--points, a smoke test of the whole gallery in seconds."),
    executor: str = EXECUTOR,
    scheduler: str = SCHEDULER,
    workers: int = WORKERS,
):
    """Build the gallery."""
    from beadflow import maps as gallery
    from beadflow.cli.parsing import check_out
    from beadflow.sweep import progress_bar

    check_out(out)

    if resolution < 2:
        raise OptionError("resolution", resolution, message=f"--resolution {resolution}; need at least 2")
    if points < 10:
        raise OptionError("points", points, message=f"--points {points}; need at least 10")
    args = [f"--out {out}"]
    if resolution != 200:
        args.append(f"--resolution {resolution}")
    if points != 80:
        args.append(f"--points {points}")
    if quick:
        args.append("--quick")
    done = gallery.build(out, resolution=resolution, n_curve=points, quick=quick, executor=executor, workers=workers,
                         scheduler=scheduler, bar=progress_bar, log=lambda msg: echo(f"... {msg}", err=True))
    readme = gallery.write_readme(out, done, command="beadflow figures " + " ".join(args))
    echo(f"{len(done)} figures and {readme} written")

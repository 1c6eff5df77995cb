"""``beadflow ingest``: run folders to per-step flow rates (steps.csv, ingest.json, run.toml, qc.png)."""
from __future__ import annotations

from pathlib import Path

import typer

from beadflow.cli import command

HELP = (
    "Turn run folders (run.toml + pressure export + balance log) into per-step flow rates.\n\n"
    "Each run gives OUT_DIR/steps.csv (one row per pressure step, SI units), ingest.json (provenance and "
    "diagnostics), a copy of run.toml and the QC figure qc.png. With one RUN_DIR the files go into OUT_DIR; "
    "with several, into OUT_DIR/<run id>/. Outputs appear whole or not at all; run folders are only read.\n\n"
    "Example: beadflow ingest data/raw/example/rigid-syringe --out out/rigid-syringe"
)


@command("ingest", help=HELP, no_args_is_help=True)
def ingest_cmd(
    run_dirs: list[Path] = typer.Argument(..., metavar="RUN_DIR...", help="Run folders, each holding a run.toml."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (new, empty, or an earlier ingest output)."),
    settle: str = typer.Option(None, "--settle", help="Time left out after each pressure change, e.g. '15 s' "
                               "(default: \\[protocol] settle, else 10 s)."),
    steps_from: str = typer.Option("auto", "--steps-from", help="Find steps from the 'target' column, the 'read' "
                                   "pressure, or 'auto' (target when it changes)."),
    balance_dialect: str = typer.Option(None, "--balance-dialect", help="kern, sics or csv (default: \\[dialect] "
                                        "balance, else detected)."),
    pressure_dialect: str = typer.Option(None, "--pressure-dialect", help="esi (default: \\[dialect] pressure, else "
                                         "detected)."),
    no_hydrostatic: bool = typer.Option(False, "--no-hydrostatic", help="Do not add the reservoir head to the "
                                        "controller pressure (p_inlet = controller pressure)."),
    drift_tolerance: float = typer.Option(0.02, "--drift-tolerance", help="A step whose second-half flow differs "
                                          "from its first half by more than this fraction (and 3 standard errors) "
                                          "is not steady."),
    empty_threshold: str = typer.Option("1 g", "--empty-threshold", help="Fall in mass between readings taken as "
                                        "a beaker emptying."),
    skip_bad_lines: bool = typer.Option(False, "--skip-bad-lines", help="Count unreadable balance lines as errors "
                                        "instead of stopping at the first."),
    no_figure: bool = typer.Option(False, "--no-figure", help="Do not draw qc.png."),
):
    from rich.progress import Progress

    from beadflow.lab.ingest import IngestSettings, ingest
    from beadflow.units import to_si

    settings = IngestSettings(
        settle=to_si(settle, "[time]", key="--settle") if settle is not None else None,
        hydrostatic=not no_hydrostatic, steps_from=steps_from, pressure_dialect=pressure_dialect,
        balance_dialect=balance_dialect, drift_tolerance=drift_tolerance,
        empty_threshold=to_si(empty_threshold, "[mass]", key="--empty-threshold"), skip_bad_lines=skip_bad_lines,
        figure=not no_figure,
    )
    with Progress(transient=True, disable=len(run_dirs) < 2, console=_stderr()) as bar:
        task = bar.add_task("ingesting", total=len(run_dirs))
        written = ingest(run_dirs, out, settings, progress=lambda _run: bar.advance(task))
    import pandas as pd

    for path in written:
        table = pd.read_csv(path / "steps.csv")
        typer.echo(f"{path}: {len(table)} steps, {int(table['steady'].sum())} steady")


def _stderr():
    from rich.console import Console

    return Console(stderr=True)

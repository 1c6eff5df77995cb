"""``beadflow run``, ``beadflow status`` and ``beadflow report``: the lab pipeline of pipeline.toml."""
from __future__ import annotations

from pathlib import Path

import typer

from beadflow.cli import command

PIPELINE_ARG = typer.Argument(None, help="pipeline.toml (default: ./pipeline.toml, the bundled example campaign).")


def _say(msg: str) -> None:
    typer.echo(msg, err=True)


@command("run", help="Run the campaign of pipeline.toml: ingest -> fit -> predict -> report, skipping up-to-date stages.")
def run_cmd(
    pipeline: Path = PIPELINE_ARG,
    force: bool = typer.Option(False, "--force", help="Rerun every stage even if it is up to date."),
    only: str = typer.Option(None, "--only", help="Run only this stage kind (ingest, fit, predict, report) or stage "
                                                  "(e.g. ingest:rigid-syringe)."),
):
    from beadflow import pipeline as pipe

    reports = pipe.run(pipeline, force=force, only=only, say=_say)
    ran = [r.name for r in reports if r.ran]
    typer.echo(f"{len(ran)} of {len(reports)} stages ran" + (f": {', '.join(ran)}" if ran else " (all up to date)"))
    pl = pipe.load(pipeline)
    report = pl.reports / pl.settings["campaign"]["name"] / "report.html"
    if report.exists():
        typer.echo(f"report: {report}")


@command("status", help="Show which stages of pipeline.toml are stale, and why (runs nothing).")
def status_cmd(pipeline: Path = PIPELINE_ARG):
    from beadflow import pipeline as pipe

    for name, stale, reasons in pipe.status(pipeline):
        typer.echo(f"{name:32s} {'STALE' if stale else 'up to date'}" + (f"  ({'; '.join(reasons)})" if stale else ""))


@command("report", help="Build the reproducibility report (the last stage of `beadflow run`) from the stage outputs.")
def report_cmd(
    pipeline: Path = PIPELINE_ARG,
    force: bool = typer.Option(False, "--force", help="Rebuild it even if it is up to date."),
):
    from beadflow import pipeline as pipe

    pipe.run(pipeline, force=force, only="report", say=_say)
    pl = pipe.load(pipeline)
    typer.echo(f"report: {pl.reports / pl.settings['campaign']['name'] / 'report.html'}")

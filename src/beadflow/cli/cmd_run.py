"""``beadflow run``, ``beadflow status`` and ``beadflow report``: the lab pipeline of pipeline.toml."""
from __future__ import annotations

import contextlib
import sys
import time
from pathlib import Path

from beadflow.cli import Argument, Option, command, echo

#: Seconds between two redraws of a stage's progress bar (it is redrawn on its ticks).
REFRESH_S = 0.1

PIPELINE_ARG = Argument(None, help="pipeline.toml (default: ./pipeline.toml, the bundled example campaign).")
WAIT_OPT = Option(600.0, "--wait", help="Seconds to wait for another `beadflow run` in the same project "
                                        "before giving up.")


def _say(msg: str) -> None:
    echo(msg, err=True)


def _stage_progress():
    """``progress(stage)`` for the engine: a live bar (rate, ETA) on stderr for a stage's inner work,
    shown once the stage has run for a second; nothing when stderr is not a terminal."""
    if not sys.stderr.isatty():
        return None
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
        TimeRemainingColumn

    from rich.progress import ProgressColumn
    from rich.text import Text

    class _Rate(ProgressColumn):
        def render(self, task):
            return Text(f"{task.speed:.1f}/s" if task.speed else "", style="progress.data.speed")

    @contextlib.contextmanager
    def progress(stage: str):
        # refreshed by the ticks, not by rich's refresh thread: a stage with no other thread can fork its
        # second core's work (beadflow.forked), which it does only while it runs a single thread
        bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), _Rate(),
                       TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(), transient=True,
                       console=Console(stderr=True), auto_refresh=False)
        task = bar.add_task(stage, total=None, visible=False)
        t0 = time.monotonic()
        shown = [0.0]

        def tick(done, total, what=None):
            now = time.monotonic()
            bar.update(task, completed=done, total=total, visible=now - t0 > 1.0,
                       description=f"{stage}: {what}" if what else stage)
            if now - shown[0] >= REFRESH_S or (total is not None and done >= total):
                shown[0] = now
                bar.refresh()

        with bar:
            yield tick

    return progress


def _report_line(pipe, pipeline) -> None:
    """The report's path, or why it is not current."""
    pl = pipe.load(pipeline)
    report = pl.reports / pl.settings["campaign"]["name"] / "report.html"
    state = {name: (stale, reasons) for name, stale, reasons in pipe.status(pipeline)}
    stale, reasons = state.get("report", (True, ["never run"]))
    if not stale and report.exists():
        echo(f"report: {report}")
    elif report.exists():
        echo(f"report: {report} is OUT OF DATE ({'; '.join(reasons)}); `beadflow run` rebuilds it")
    else:
        echo(f"report: not built ({'; '.join(reasons)})")


@command("run", help="Run the campaign of pipeline.toml: ingest -> fit -> predict -> report, skipping up-to-date stages.")
def run_cmd(
    pipeline: Path = PIPELINE_ARG,
    force: bool = Option(False, "--force", help="Rerun every stage (with --only: the stages chosen) even if it "
                                                "is up to date."),
    only: str = Option(None, "--only", help="Run only this stage kind (ingest, fit, predict, report) or stage "
                                            "(e.g. ingest:rigid-syringe), and then what depends on it."),
    wait: float = WAIT_OPT,
):
    from beadflow import pipeline as pipe

    reports = pipe.run(pipeline, force=force, only=only, say=_say, progress=_stage_progress(), wait=wait)
    ran = [r.name for r in reports if r.ran]
    echo(f"{len(ran)} of {len(reports)} stages ran" + (f": {', '.join(ran)}" if ran else " (all up to date)"))
    _report_line(pipe, pipeline)


@command("status", help="Show which stages of pipeline.toml are stale, and why (runs nothing).")
def status_cmd(pipeline: Path = PIPELINE_ARG):
    from beadflow import pipeline as pipe

    for name, stale, reasons in pipe.status(pipeline):
        echo(f"{name:32s} {'STALE' if stale else 'up to date'}" + (f"  ({'; '.join(reasons)})" if stale else ""))


@command("report", help="Build the reproducibility report (the last stage of `beadflow run`) from the stage outputs.")
def report_cmd(
    pipeline: Path = PIPELINE_ARG,
    force: bool = Option(False, "--force", help="Rebuild it even if it is up to date."),
    wait: float = WAIT_OPT,
):
    from beadflow import pipeline as pipe

    pipe.run(pipeline, force=force, only="report", say=_say, progress=_stage_progress(), wait=wait)
    _report_line(pipe, pipeline)

"""``beadflow ingest``: run folders to per-step flow rates (steps.csv, ingest.json, run.toml, qc.png)."""
from __future__ import annotations

from pathlib import Path


from beadflow.cli import Argument, Option, command, echo

HELP = (
    "Turn run folders (run.toml + pressure export + balance log) into per-step flow rates.\n\n"
    "Each run gives OUT_DIR/steps.csv (one row per pressure step, SI units), ingest.json (provenance and "
    "diagnostics), a copy of run.toml and the QC figure qc.png. With one RUN_DIR the files go into OUT_DIR; "
    "with several, into OUT_DIR/<run id>/. Outputs appear whole or not at all; run folders are only read.\n\n"
    "Example: beadflow ingest data/raw/example/rigid-syringe --out out/rigid-syringe"
)


@command("ingest", help=HELP, no_args_is_help=True)
def ingest_cmd(
    run_dirs: list[Path] = Argument(..., metavar="RUN_DIR...", help="Run folders, each holding a run.toml."),
    out: Path = Option(..., "--out", "-o", help="Output folder (new, empty, or an earlier ingest output)."),
    settle: str = Option(None, "--settle", help="Time left out after each pressure change, e.g. '15 s' "
                               "(default: the run.toml [protocol] settle, else 10 s)."),
    steps_from: str = Option("auto", "--steps-from", help="Find steps from the 'target' column, the 'read' "
                                   "pressure, or 'auto' (target when it changes)."),
    balance_dialect: str = Option(None, "--balance-dialect", help="kern, sics or csv (default: the run.toml [dialect] "
                                        "balance, else detected)."),
    pressure_dialect: str = Option(None, "--pressure-dialect", help="esi (default: the run.toml [dialect] pressure, else "
                                         "detected)."),
    no_hydrostatic: bool = Option(False, "--no-hydrostatic", help="Do not add the reservoir head to the "
                                        "controller pressure (p_inlet = controller pressure)."),
    drift_tolerance: float = Option(0.02, "--drift-tolerance", help="A step whose second-half flow differs "
                                          "from its first half by more than this fraction (and 3 standard errors) "
                                          "is not steady."),
    empty_threshold: str = Option("1 g", "--empty-threshold", help="Fall in mass between readings taken as "
                                        "a beaker emptying."),
    skip_bad_lines: bool = Option(False, "--skip-bad-lines", help="Count unreadable balance lines as errors "
                                        "instead of stopping at the first."),
    no_figure: bool = Option(False, "--no-figure", help="Do not draw qc.png."),
    bin_first: str = Option("1 s", "--bin-first", help="Start of the first within-step bin of relaxation.csv "
                                  "after each change; the bins double in length from there."),
):
    from beadflow.lab.ingest import IngestSettings, ingest
    from beadflow.units import to_si

    settings = IngestSettings(
        settle=to_si(settle, "[time]", key="--settle") if settle is not None else None,
        hydrostatic=not no_hydrostatic, steps_from=steps_from, pressure_dialect=pressure_dialect,
        balance_dialect=balance_dialect, drift_tolerance=drift_tolerance,
        empty_threshold=to_si(empty_threshold, "[mass]", key="--empty-threshold"), skip_bad_lines=skip_bad_lines,
        figure=not no_figure, bin_first=to_si(bin_first, "[time]", key="--bin-first"),
    )
    console = _stderr()
    with _bar(console) as bar:
        runs = bar.add_task("runs", total=len(run_dirs), visible=len(run_dirs) > 1)
        tasks = {}

        def monitor(task, done, total):
            if task not in tasks:
                tasks[task] = bar.add_task(task, total=total)
            bar.update(tasks[task], completed=done, total=total)

        written = ingest(run_dirs, out, settings, progress=lambda _run: bar.advance(runs), monitor=monitor)
    import json

    import pandas as pd

    for path in written:
        table = pd.read_csv(path / "steps.csv")
        echo(f"{path}: {len(table)} steps, {int(table['steady'].sum())} steady")
        for warning in json.loads((path / "ingest.json").read_text(encoding="utf-8")).get("warnings", []):
            echo(f"beadflow: warning: {' '.join(str(warning).split())}", err=True)


def _bar(console):
    """A live bar per task (reading a log, in bytes; steps; the figure) with rate and time left; it
    shows only on a terminal and disappears when done."""
    from rich.progress import (BarColumn, DownloadColumn, MofNCompleteColumn, Progress, TaskProgressColumn,
                               TextColumn, TimeRemainingColumn, TransferSpeedColumn)

    class _Amount(MofNCompleteColumn):
        def render(self, task):  # bytes for reading tasks, counts otherwise
            if "reading" in task.description:
                return DownloadColumn().render(task)
            return super().render(task)

    class _Rate(TransferSpeedColumn):
        def render(self, task):
            if "reading" in task.description:
                return super().render(task)
            speed = task.finished_speed or task.speed
            from rich.text import Text

            return Text(f"{speed:.1f}/s" if speed else "", style="progress.data.speed")

    return Progress(TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(), _Amount(), _Rate(),
                    TimeRemainingColumn(), console=console, transient=True, disable=not console.is_terminal)


def _stderr():
    from rich.console import Console

    return Console(stderr=True)

"""``beadflow bench``: the accuracy/time trade-off of both solution methods."""
from __future__ import annotations

from pathlib import Path


from beadflow.cli import Option, command, echo


@command("bench", help="Time both solution methods over a ladder of tolerances on a fixed panel of cases; "
                       "write bench.csv, bench.md and bench.png.")
def bench_cmd(
    out: Path = Option(Path("bench-out"), "--out", help="Folder for bench.csv, bench.md and bench.png."),
    repeats: int = Option(5, "--repeats", min=1, help="Timed repeats per point (the median is kept)."),
    quick: bool = Option(False, "--quick", help="A short ladder, for a smoke test (about 14 s of CPU; "
                               "under load, more wall time)."),
):
    from rich.progress import Progress

    from beadflow import bench
    from beadflow.cli.parsing import check_out

    check_out(out)

    rtols, Ms = (bench.QUICK_RTOLS, bench.QUICK_M) if quick else (bench.KIRCHHOFF_RTOLS, bench.NEWTON_FD_M)
    n = sum(len(rtols) + (len(Ms) if case.exists else 0) for case in bench.PANEL)
    with Progress(transient=True) as prog:
        task = prog.add_task("benchmarking", total=n)
        df = bench.run(repeats=repeats, quick=quick, progress=lambda: prog.advance(task))
    paths = bench.write(df, out)
    echo(bench.markdown(df))
    echo("written: " + ", ".join(str(p) for p in paths.values()))

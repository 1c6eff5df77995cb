"""Time what `beadflow run --force` does on the example campaign: one CLI process, every stage.

    .venv/bin/python benchmarks/bench_pipeline.py [--repeats 3] [--against OTHER/src]

Each repeat copies the bundled example (of the tree that runs) into a temporary folder (the repository is
not touched) and runs ``beadflow run --force pipeline.toml`` there in a fresh process, as a user would and
with what the CLI runs by default: process start, imports, every stage and the report (HTML, JSON, PDF).
Reported: the median wall time and CPU seconds of the whole process (user + system of it and of every
child it waited for, from ``getrusage``: work done in forked children counts), the CPU seconds of each
stage (imports a stage triggers count in that stage; so do the children it forked: the report's sections,
the prediction's slices, and a stage run beside another in a forked child, counted from the end of the
other one, after which the child is reaped), and the second, skipping run.
``--against`` alternates every repeat with the same run on another source tree (e.g. ``git archive`` of an
older commit unpacked, its ``src/``; its example campaign, or this tree's when it has none), so both see the
same machine load; ``uptime`` is printed. The stage
table is printed as Markdown (docs/pipeline.md quotes it).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Runs the CLI's `run` command in this process, noting the CPU time at every stage message.
DRIVER = r"""
import json, resource, sys, time
def cpu():  # this process and the children it has waited for (the forked stages and report sections)
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime
c0, w0 = time.process_time(), time.perf_counter()
import beadflow.cli as cli
import beadflow.cli.cmd_run as cmd_run
marks = []
say = cmd_run._say
def _say(msg):
    marks.append((msg, cpu(), time.perf_counter()))
    say(msg)
cmd_run._say = _say
record = sys.argv[0] + ".json"
sys.argv = ["beadflow"] + sys.argv[1:]
try:
    cli.main()
except SystemExit as e:
    if e.code:
        raise
json.dump({"marks": marks, "cpu": time.process_time() - c0, "wall": time.perf_counter() - w0}, open(record, "w"))
"""


def campaign(where: Path, root: Path) -> Path:
    shutil.copytree(root / "data" / "raw" / "example", where / "raw",
                    ignore=shutil.ignore_patterns("*.scene.toml", "truth.json"))
    text = (root / "pipeline.toml").read_text().replace('raw = "data/raw/example"', 'raw = "raw"')
    text = text.replace('processed = "data/processed/example"', 'processed = "processed"')
    (where / "pipeline.toml").write_text(text)
    return where / "pipeline.toml"


def one_run(src: Path, root: Path, force: bool = True, where: Path | None = None) -> dict:
    """One CLI process of `beadflow run [--force]`; per stage CPU seconds, whole-process wall and CPU."""
    tmp = where or Path(tempfile.mkdtemp(prefix="bench-pipeline-"))
    path = tmp / "pipeline.toml" if where else campaign(tmp, root)
    driver = tmp / "driver.py"
    driver.write_text(DRIVER)
    env = dict(os.environ, PYTHONPATH=str(src), MPLBACKEND="Agg")
    args = [sys.executable, str(driver), "run", str(path)] + (["--force"] if force else [])
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run(args, env=env, cwd=tmp, capture_output=True, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if out.returncode:
        raise SystemExit(f"`beadflow run` failed ({src}):\n{out.stderr[-2000:]}")
    rec = json.loads((tmp / "driver.py.json").read_text())
    rec["cpu_all"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    # a stage's CPU: this process's and its waited-for children's, from its start to its end; a stage run
    # beside another (in a forked child, reaped after the other ends) from the other's end to its own
    stages, start, after = {}, {}, {}
    for msg, cpu, _wall in rec["marks"]:
        name, _, what = msg.partition(": ")
        if what.startswith("running"):
            other = what.partition(", beside ")[2]
            if other:
                after[other] = name
            else:
                start[name] = cpu
        elif what.startswith("done") and name in start:
            stages[name] = cpu - start[name]
            if name in after:
                start[after.pop(name)] = cpu
    rec["stages"] = stages
    rec["dir"] = tmp
    return rec


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "uptime: n/a"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--against", type=Path, help="another beadflow source tree (its src/), alternated with this one")
    args = ap.parse_args()
    trees = {"this": ROOT / "src"}
    if args.against:
        trees["against"] = args.against.resolve()
    runs = {k: [] for k in trees}
    print(_uptime())
    for _ in range(args.repeats):
        for key, src in trees.items():
            # the other tree's own example, or this one's when it has none (a `git archive` of src/ only; the
            # example's raw data and pipeline.toml are the same since f1eba80)
            root = src.parent if (src.parent / "pipeline.toml").exists() else ROOT
            rec = one_run(src, root)
            again = one_run(src, root, force=False, where=rec["dir"])
            rec["again_wall"] = again["wall"]
            shutil.rmtree(rec["dir"], ignore_errors=True)
            runs[key].append(rec)
            print(f"  {key}: {rec['wall']:.1f} s wall, {rec['cpu_all']:.1f} s CPU ({rec['cpu']:.1f} s in the main "
                  f"process after its start)", flush=True)
    print(_uptime())
    for key, recs in runs.items():
        wall = [r["wall"] for r in recs]
        print(f"{key} ({trees[key]}): `beadflow run --force` median {statistics.median(wall):.1f} s wall "
              f"(min {min(wall):.1f}, max {max(wall):.1f}), {statistics.median(r['cpu_all'] for r in recs):.1f} s CPU "
              f"over {len(recs)}; up-to-date rerun {statistics.median(r['again_wall'] for r in recs):.2f} s")
    names = list(dict.fromkeys(n for recs in runs.values() for r in recs for n in r["stages"]))
    med = lambda recs, f: statistics.median(f(r) for r in recs)
    print("| stage (median CPU s) | " + " | ".join(runs) + " |")
    print("|---|" + "---:|" * len(runs))
    for n in names:
        print(f"| {n} | " + " | ".join(f"{med(recs, lambda r: r['stages'].get(n, float('nan'))):.1f}"
                                       for recs in runs.values()) + " |")
    print("| outside the stages (start, imports, checks) | " + " | ".join(
        f"{med(recs, lambda r: r['cpu_all'] - sum(r['stages'].values())):.1f}" for recs in runs.values()) + " |")
    print("| whole process | " + " | ".join(f"{med(recs, lambda r: r['cpu_all']):.1f}" for recs in runs.values()) + " |")
    if len(runs) == 2:
        a, b = (med(recs, lambda r: r["cpu_all"]) for recs in runs.values())
        print(f"against / this: {b / a:.2f}x in CPU seconds")


if __name__ == "__main__":
    main()

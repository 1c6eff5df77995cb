"""Time the campaign's figures: every figure `beadflow run` draws on the example, one function at a time.

    .venv/bin/python benchmarks/bench_figures.py [--repeats 5] [--against OTHER/src] [--campaign DIR]

The example campaign is run once (this tree, into a temporary folder; or ``--campaign``: a folder where it
ran) for the stage outputs; then each repeat is a fresh process that draws every figure twice, in the order
the campaign does, and prints the CPU seconds (``time.process_time``) of each figure function, both drawings
(the first pays for the fonts and caches it is first to use, the second is the figure's own cost): the
ingest QC figures, the fit and prediction figures of the CLI, the report's own figures (validity, parity,
regime map drawing without its computation, the transients). ``--against`` alternates every repeat with
the same drawing on another source tree (its ``src/``), so both see the same machine load; medians and
``uptime`` are printed. The figures are written into the temporary folder (``--keep`` keeps them, to look).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Draws every figure of the campaign in ``argv[1]`` (twice: untimed, then timed) into ``argv[2]``.
WORKER = r"""
import json, sys, time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

camp, out = Path(sys.argv[1]), Path(sys.argv[2])
out.mkdir(parents=True, exist_ok=True)
from beadflow.pipeline.config import load
from beadflow.pipeline.engine import build_stages
from beadflow.lab.ingest import IngestSettings, analyse_run
from beadflow.lab.qc import qc_figure
from beadflow.fit.figures import fit_figure, prediction_figure
from beadflow.report import figures as rf
from beadflow.report.assemble import read_campaign
from beadflow.report.build import figure_from_matplotlib
from beadflow.report.transient import draw_run, hold_results
import beadflow.maps as maps

pl = load(camp / "pipeline.toml")
proc = pl.processed
ingest_out = {r.name: proc / "ingest" / r.name for r in pl.rigid_runs + pl.flexible_runs}
fit_out = proc / "fit"
predicted = [proc / "predict" / r.name for r in pl.flexible_runs + pl.rigid_runs]
s = pl.settings["ingest"]
analyses = {r.name: analyse_run(r, IngestSettings(hydrostatic=s["hydrostatic"], steps_from=s["steps_from"],
                                                  drift_tolerance=s["drift_tolerance"]))
            for r in pl.rigid_runs + pl.flexible_runs}
fit_steps, fit_curve = pd.read_csv(fit_out / "fit_steps.csv"), pd.read_csv(fit_out / "fit_curve.csv")
preds = {}
for d in predicted:
    pj = json.loads((d / "prediction.json").read_text())
    preds[d.name] = SimpleNamespace(run=SimpleNamespace(name=d.name), table=pd.read_csv(d / "prediction.csv"),
                                    summary=lambda pj=pj: pj, fit_steps=fit_steps, fit_curve=fit_curve)
c = read_campaign(pl, ingest_out, fit_out, predicted)
u = c.units
computed = {}
compute_map = maps.compute_map
def cached_map(*a, **k):  # the map's computation is not a figure's cost: computed once, outside the timing
    key = repr((a, sorted(k.items())))
    if key not in computed:
        computed[key] = compute_map(*a, **k)
    return computed[key]
maps.compute_map = cached_map

jobs = {}
for name, a in analyses.items():
    jobs[f"qc_figure {name}"] = lambda a=a, name=name: qc_figure(a, out / f"qc-{name}.png")
jobs["fit_figure"] = lambda: fit_figure(None, fit_steps, fit_curve, out / "fit.png")
for name, p in preds.items():
    jobs[f"prediction_figure {name}"] = lambda p=p, name=name: prediction_figure(p, out / f"prediction-{name}.png")
def keep(fig):
    (out / f"report-{fig.key}.png").write_bytes(fig.png)
jobs["report validity_figure"] = lambda: keep(rf.validity_figure({n: p.table for n, p in c.preds.items()}, u,
                                                                  {n: p.summary["wall"] for n, p in c.preds.items()}))
jobs["report parity_figure"] = lambda: keep(rf.parity_figure({n: (p.table, p.summary["wall"])
                                                              for n, p in c.preds.items()}, u))
wall = c.preds[c.flexible[0]].summary["wall"]
regime_map = lambda: rf.regime_map_figure(c.pl, {n: i.dir for n, i in c.ingests.items()}, c.fit, u,
                                          resolution=c.settings["report"]["map_resolution"], wall=wall)
drawing = maps.plot_map, rf.figure_from_matplotlib
maps.plot_map = rf.figure_from_matplotlib = lambda *a, **k: None
regime_map()  # the map computed (and kept) here: what is timed is its drawing
maps.plot_map, rf.figure_from_matplotlib = drawing
jobs["report regime_map_figure (drawing)"] = lambda: keep(regime_map()[0])
for name in c.ingests:
    held = hold_results(c, name)
    if isinstance(held, str):
        continue
    table_, (t, q), model = held
    steps = c.ingests[name].steps
    steps = steps[np.isfinite(steps["p_inlet_Pa"].to_numpy(float))]
    jobs[f"report draw_run {name}"] = lambda name=name, steps=steps, t=t, q=q, w=model["wall"]: keep(
        figure_from_matplotlib(draw_run(name, steps, t, q, u, w), f"transient-{name}", ""))
cpu = {}
for what, job in jobs.items():  # in the order the campaign draws them: the first drawing pays for fonts, caches
    c0 = time.process_time()
    job()
    cpu[f"{what} (first)"] = time.process_time() - c0
for what, job in jobs.items():
    c0 = time.process_time()
    job()
    cpu[what] = time.process_time() - c0
print(json.dumps(cpu))
"""


def run_campaign(where: Path) -> Path:
    """The example campaign run once (this tree) in ``where``: the stage outputs the figures are drawn from."""
    from bench_pipeline import campaign

    toml = campaign(where, ROOT)
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), MPLBACKEND="Agg")
    subprocess.run([sys.executable, "-m", "beadflow", "run", "--force", str(toml)], cwd=where, env=env, check=True,
                   stdout=subprocess.DEVNULL)
    return where


def draw(src: Path, camp: Path, out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, "-c", WORKER, str(camp), str(out)], env=env, check=True,
                       capture_output=True, text=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--against", type=Path, help="another source tree (its src/), alternated with this one")
    ap.add_argument("--campaign", type=Path, help="a folder where the example campaign ran (default: run it once)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder (the figures drawn)")
    a = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).parent))
    tmp = Path(tempfile.mkdtemp(prefix="bench-figures-"))
    try:
        camp = a.campaign.resolve() if a.campaign else run_campaign(tmp / "campaign")
        trees = {"this tree": ROOT / "src"} | ({"against": a.against.resolve()} if a.against else {})
        times = {k: [] for k in trees}
        for r in range(a.repeats):
            for k, src in trees.items():
                times[k].append(draw(src, camp, tmp / k.replace(" ", "-")))
        print(subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
        names = list(times["this tree"][0])
        med = {k: {n: statistics.median(t[n] for t in runs if n in t) for n in names if n in runs[0]}
               for k, runs in times.items()}
        head = "| figure | " + " | ".join(f"{k} (CPU s)" for k in trees) + (" | ratio |" if a.against else " |")
        print(f"medians of {a.repeats} repeats\n" + head)
        print("|---" * (len(trees) + 1 + bool(a.against)) + "|")
        for n in names + ["total (first)", "total"]:
            first = n.endswith("(first)")
            v = {k: (sum(x for name, x in m.items() if name.endswith("(first)") == first) if n.startswith("total")
                     else m.get(n)) for k, m in med.items()}
            cells = " | ".join("n/a" if x is None else f"{x:.3f}" for x in v.values())
            ratio = f" | {v['against'] / v['this tree']:.2f}" if a.against and v.get("against") else ""
            print(f"| {n} | {cells}{ratio} |")
    finally:
        if a.keep:
            print(f"figures kept in {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()

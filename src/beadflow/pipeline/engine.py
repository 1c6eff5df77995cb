"""The lab pipeline: ``pipeline.toml`` -> ingest -> fit -> predict -> report, each stage cached.

Each stage writes its outputs into a temporary folder that replaces the old one only when complete, and
the lock is updated after that, so an interrupted run loses at most the stage it was in.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from beadflow.fileio import atomic_dir, sha256_file
from beadflow.pipeline import stages as bodies
from beadflow.pipeline.cache import Lock, Stage, _files_of, _hash_inputs, _rel, staleness
from beadflow.pipeline.config import STAGE_TABLES, Pipeline, load
from beadflow.provenance import package_version


def _remove_leftovers(out: Path) -> None:
    """Delete temporary folders an interrupted run of this stage left beside its output."""
    import shutil

    if out.parent.is_dir():
        for p in out.parent.glob(f".{out.name}.*.tmp"):
            shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)


@dataclass
class StageReport:
    name: str
    ran: bool
    reasons: list
    seconds: float = 0.0


def execute(stages: list[Stage], lock: Lock, base: Path, *, force=False, only=None, say=print) -> list[StageReport]:
    """Run the stages in order, skipping those that are up to date (or not selected by ``only``)."""
    reports = []
    for st in stages:
        if only is not None and st.kind != only and st.name != only:
            continue
        stale, reasons, _ = staleness(st, lock, base)
        if force:
            stale, reasons = True, ["--force"]
        if not stale:
            say(f"{st.name}: up to date, skipped")
            reports.append(StageReport(st.name, False, []))
            continue
        say(f"{st.name}: running ({'; '.join(reasons)})")
        t0 = time.perf_counter()
        _remove_leftovers(st.out)
        inputs = _hash_inputs(st, base)
        with atomic_dir(st.out) as tmp:
            st.body(tmp)
        outputs = {_rel(p, base): sha256_file(p) for p in _files_of(st.out)}
        lock.set(st.name, {"key": st.key(inputs), "inputs": inputs, "params": st.params,
                           "version": package_version(), "outputs": outputs})
        dt = time.perf_counter() - t0
        say(f"{st.name}: done in {dt:.1f} s")
        reports.append(StageReport(st.name, True, reasons, dt))
    return reports


# ------------------------------------------------------------------------------------ the campaign
def _run_inputs(run_dir: Path) -> list[Path]:
    """The raw files ingest reads for a run: run.toml and the two logs it names."""
    from beadflow.lab.scene import Scene

    scene = Scene.load(run_dir)
    return [scene.source, scene.pressure_path, scene.balance_path]


def _run_name(run_dir: Path) -> str:
    return run_dir.name


def _ingest_body(run_dir: Path, settings: dict):
    def body(tmp: Path):
        from beadflow.lab.ingest import IngestSettings, analyse_run, write_run
        from beadflow.units import to_si

        kw = dict(hydrostatic=settings["hydrostatic"], steps_from=settings["steps_from"],
                  drift_tolerance=settings["drift_tolerance"], skip_bad_lines=settings["skip_bad_lines"])
        if settings["settle"]:
            kw["settle"] = to_si(settings["settle"], "[time]", key="ingest.settle")
        write_run(analyse_run(run_dir, IngestSettings(**kw)), tmp)
    return body


def build_stages(pl: Pipeline) -> list[Stage]:
    """The stages of a campaign, in the order they run."""
    s = pl.settings
    proc = pl.processed
    stages = []
    ingest_out = {}
    for run in pl.rigid_runs + pl.flexible_runs:
        name = _run_name(run)
        out = proc / "ingest" / name
        ingest_out[name] = out
        stages.append(Stage(f"ingest:{name}", "ingest", _run_inputs(run), {"ingest": s["ingest"]}, out,
                            _ingest_body(run, s["ingest"])))
    rigid = [ingest_out[_run_name(r)] for r in pl.rigid_runs]
    flexible = [ingest_out[_run_name(r)] for r in pl.flexible_runs]
    fit_out = proc / "fit"
    params = {t: s[t] for t in STAGE_TABLES["fit"]}
    stages.append(Stage("fit", "fit", rigid, params, fit_out, bodies.fit_body(rigid, s)))
    predicted = []
    targets = [(d, "flexible") for d in flexible] + ([(d, "rigid") for d in rigid] if s["predict"]["rigid"] else [])
    for d, kind in targets:
        out = proc / "predict" / d.name
        predicted.append(out)
        params = {t: s[t] for t in STAGE_TABLES["predict"]}
        stages.append(Stage(f"predict:{d.name}", "predict", [fit_out, d], params, out,
                            bodies.predict_body(fit_out, d, kind, s)))
    report_out = pl.reports / s["campaign"]["name"]
    params = {t: s[t] for t in STAGE_TABLES["report"]}
    stages.append(Stage("report", "report", [pl.path, *ingest_out.values(), fit_out, *predicted], params, report_out,
                        bodies.report_body(pl, ingest_out, fit_out, predicted)))
    return stages


def run(path=None, *, force=False, only=None, say=print) -> list[StageReport]:
    """Run the campaign of ``pipeline.toml`` (the stages that are stale, or ``only`` one kind or stage)."""
    pl = load(path)
    stages = build_stages(pl)
    known = {st.kind for st in stages} | {st.name for st in stages}
    if only is not None and only not in known:
        from beadflow.errors import OptionError

        raise OptionError("--only", only, sorted(known))
    pl.processed.mkdir(parents=True, exist_ok=True)
    lock = Lock(pl.processed / "pipeline.lock.json")
    return execute(stages, lock, pl.root, force=force, only=only, say=say)


def status(path=None) -> list[tuple[str, bool, list]]:
    """``[(stage, stale, reasons)]`` without running anything; a stage after a stale one is stale too."""
    pl = load(path)
    lock = Lock(pl.processed / "pipeline.lock.json")
    out = []
    stale_outs = {}
    for st in build_stages(pl):
        stale, reasons, _ = staleness(st, lock, pl.root)
        upstream = [stale_outs[Path(i)] for i in st.inputs if Path(i) in stale_outs]
        if upstream:
            stale = True
            reasons = reasons + [f"after {', '.join(upstream)}"] if reasons != ["its inputs do not exist yet"] else \
                [f"after {', '.join(upstream)}"]
        if stale:
            stale_outs[st.out] = st.name
        out.append((st.name, stale, reasons))
    return out


"""The lab pipeline: ``pipeline.toml`` -> ingest -> fit -> predict -> report, each stage cached.

Each stage writes its outputs into a staging folder whose files move into place only when complete
(:func:`beadflow.fileio.atomic_dir`: files a user added to an output folder stay), and the lock is
updated after that, so an interrupted run loses at most the stage it was in. Before the first stage,
every output folder is checked (not raw data, beadflow's own, writable); one ``run`` at a time holds
``<processed>/.pipeline.run.lock`` (``fcntl.flock``, released by the kernel even on ``kill -9``).
"""
from __future__ import annotations

import contextlib
import importlib
import inspect
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from beadflow import fileio, forked
from beadflow.errors import InputError
from beadflow.fileio import atomic_dir, sha256_file
from beadflow.pipeline import stages as bodies
from beadflow.pipeline.cache import Lock, Stage, _files_of, _hash_inputs, _rel, staleness
from beadflow.pipeline.config import STAGE_TABLES, Pipeline, load
from beadflow.provenance import code_hash, package_version

#: seconds a second ``beadflow run`` waits for the first one by default
WAIT = 600.0
RUN_LOCK = ".pipeline.run.lock"
#: What a stage's body imports, imported before a second stage of its kind is forked beside it (once for both
#: processes, not once in each: matplotlib and pandas are most of a first ingest's second)
INGEST_WARM = ("beadflow.lab.ingest", "beadflow.lab.qc", "matplotlib.figure", "matplotlib.backends.backend_agg")
PREDICT_WARM = ("beadflow.fit.predict", "beadflow.fit.figures", "matplotlib.figure", "matplotlib.backends.backend_agg")


@dataclass
class StageReport:
    name: str
    ran: bool
    reasons: list
    seconds: float = 0.0
    stale_inputs: list = field(default_factory=list)


def _accepts(fn, name: str) -> bool:
    try:
        return name in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False


def _downstream(stages: list[Stage], chosen: set[str]) -> set[str]:
    """``chosen`` and every stage that reads, directly or not, the outputs of one of them."""
    out = set(chosen)
    produced = {}
    for st in stages:
        produced[st.out] = st.name
        if any(produced.get(Path(i)) in out for i in st.inputs):
            out.add(st.name)
    return out


def _upstream_stale(st: Stage, stale_outs: dict) -> list[str]:
    return [stale_outs[Path(i)] for i in st.inputs if Path(i) in stale_outs]


@contextlib.contextmanager
def _no_progress(_name):
    yield None


def _may_run(stages: list[Stage], lock: Lock, base: Path, force: bool, only) -> set[str]:
    """The stages that this run may write: those selected that are stale, forced, or after one that may run."""
    chosen = {st.name for st in stages if only is None or st.kind == only or st.name == only}
    selected = _downstream(stages, chosen) if only is not None else chosen
    out, outs = set(), set()
    for st in stages:
        runs = st.name in selected and ((force and st.name in chosen) or staleness(st, lock, base)[0]
                                        or any(Path(i) in outs for i in st.inputs))
        if runs:
            out.add(st.name)
            outs.add(st.out)
    return out


def check_outputs(stages: list[Stage], lock: Lock, base: Path, *, force=False, only=None) -> None:
    """Before any work: each stage's output folder is not raw data, not a link and holds none reaching
    raw data or outside the project, is beadflow's by its manifest (or new or empty), and can be written;
    the outputs of each stage that will run are as beadflow wrote them. Each refusal names the folder."""
    will = _may_run(stages, lock, base, force, only)
    for st in stages:
        fileio.check_raw(st.out, convention=False)
        fileio.claim_dir(st.out, f"output of stage {st.name}", verify=st.name in will)
        fileio.check_links(st.out, base)
        if st.name in will:
            fileio.probe_writable(st.out)


def execute(stages: list[Stage], lock: Lock, base: Path, *, force=False, only=None, say=print,
            progress=None) -> list[StageReport]:
    """Run the stages in order, skipping those that are up to date.

    ``only`` (a stage kind or name) runs those stages (all of them with ``force``) and then every
    stage that depends on them and is stale as a result; a selected stage built on stale stages
    outside the selection is reported (``StageReport.stale_inputs`` and a warning through ``say``).
    ``progress(stage_name)`` is a context manager yielding ``callback(done, total, what=None)`` or None.

    Two stages of one kind that both run (two ingests, two predictions: neither reads the other's outputs)
    run at once, the second in a forked child (:func:`beadflow.forked.start`) that writes only into its
    own staging folder; this process moves both into place and records them, in order. Where nothing can
    fork, they run one after the other, with the same outputs.
    """
    progress = progress or _no_progress
    chosen = {st.name for st in stages if only is None or st.kind == only or st.name == only}
    selected = _downstream(stages, chosen) if only is not None else chosen
    reports: dict = {}
    stale_outs: dict = {}
    decided: set = set()

    def decide(st):
        """``(reasons, upstream)`` if ``st`` runs; None (said, reported) if it does not."""
        decided.add(st.name)
        stale, reasons, _ = staleness(st, lock, base)
        upstream = _upstream_stale(st, stale_outs)
        if st.name not in selected:
            if stale or upstream:
                stale_outs[st.out] = st.name
            return None
        if reasons == ["its inputs do not exist yet"] and st.name not in chosen:
            say(f"{st.name}: skipped, its inputs do not exist yet (run the stages before it)")
            stale_outs[st.out] = st.name
            return None
        if force and st.name in chosen:
            stale, reasons = True, ["--force"]
        if upstream:
            say(f"warning: {st.name} is built on stale stages ({', '.join(upstream)}); "
                "`beadflow run` brings every stage up to date")
        if not stale:
            say(f"{st.name}: up to date, skipped")
            reports[st.name] = StageReport(st.name, False, [], stale_inputs=upstream)
            if upstream:
                stale_outs[st.out] = st.name
            return None
        return reasons, upstream

    def record(st, tmp, inputs):
        if st.read is not None:  # the hashes of the bytes the stage parsed, whatever the files hold now
            inputs = {**inputs, **{_rel(p, base): h for p, h in st.read(tmp).items()}}
        return inputs

    def commit(st, inputs, reasons, upstream, dt):
        outputs = {_rel(p, base): sha256_file(p) for p in _files_of(st.out)}
        lock.set(st.name, {"key": st.key(inputs), "inputs": inputs, "params": st.params,
                           "version": package_version(), "code": code_hash(), "outputs": outputs})
        say(f"{st.name}: done in {dt:.1f} s")
        reports[st.name] = StageReport(st.name, True, reasons, dt, stale_inputs=upstream)
        if upstream:
            stale_outs[st.out] = st.name

    for k, st in enumerate(stages):
        if st.name in decided:
            continue
        plan = decide(st)
        if plan is None:
            continue
        beside = None
        for other in stages[k + 1:] if forked.can_fork() else ():
            if other.kind != st.kind:
                break
            if other.name not in decided and (p := decide(other)) is not None:
                beside = (other, p)
                break
        say(f"{st.name}: running ({'; '.join(plan[0])})")
        t0 = time.perf_counter()
        inputs = _hash_inputs(st, base)
        with contextlib.ExitStack() as later:
            if beside is not None:
                other, (o_reasons, o_upstream) = beside
                say(f"{other.name}: running ({'; '.join(o_reasons)}), beside {st.name}")
                o_inputs = _hash_inputs(other, base)
                o_tmp = later.enter_context(atomic_dir(other.out))
                for name in other.warm:  # imported here, before the fork: once for both processes
                    importlib.import_module(name)
                o_result = later.enter_context(forked.running(_timed, other.body, o_tmp))
            with atomic_dir(st.out) as tmp, progress(st.name) as tick:
                if tick is not None and _accepts(st.body, "progress"):
                    st.body(tmp, progress=tick)
                else:
                    st.body(tmp)
                inputs = record(st, tmp, inputs)
            commit(st, inputs, *plan, time.perf_counter() - t0)
            if beside is not None:
                o_dt = o_result()
                o_inputs = record(other, o_tmp, o_inputs)
                later.close()  # its staging folder moves into place
                commit(other, o_inputs, o_reasons, o_upstream, o_dt)
    return [reports[st.name] for st in stages if st.name in reports]


def _timed(body, tmp: Path) -> float:
    """``body(tmp)`` and the seconds it took (in the process that ran it)."""
    t0 = time.perf_counter()
    body(tmp)
    return time.perf_counter() - t0


@contextlib.contextmanager
def run_lock(processed: Path, *, wait: float = WAIT, say=print):
    """Hold the project's run lock: one ``beadflow run`` at a time writes into ``processed``.

    A second one says it waits, and gives up after ``wait`` seconds with an error.
    """
    import fcntl

    path = processed / RUN_LOCK
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        t0 = time.monotonic()
        told = False
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if not told:
                    holder = os.pread(fd, 32, 0).decode(errors="replace").strip()
                    say(f"waiting for the other beadflow run{f' (pid {holder})' if holder else ''} in {processed} "
                        f"to finish (up to {wait:g} s) ...")
                    told = True
                if time.monotonic() - t0 >= wait:
                    raise InputError(f"another beadflow run still holds the project's lock after {wait:g} s; "
                                     "wait for it to finish, or give a longer --wait", path=path) from None
                time.sleep(0.2)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)


# ------------------------------------------------------------------------------------ the campaign
def _run_inputs(run_dir: Path) -> list[Path]:
    """The raw files ingest reads for a run: run.toml and the two logs it names."""
    from beadflow.lab.scene import Scene

    scene = Scene.load(run_dir)
    return [scene.source, scene.pressure_path, scene.balance_path]


def _run_name(run_dir: Path) -> str:
    return run_dir.name


def _ingest_read(run_dir: Path):
    """The sha256 of the raw bytes an ingest parsed, from the ``ingest.json`` it staged."""
    def read(tmp: Path) -> dict:
        import json

        inputs = json.loads((tmp / "ingest.json").read_text(encoding="utf-8"))["inputs"]
        keys = dict(zip(("run.toml", "pressure", "balance"), _run_inputs(run_dir)))
        return {keys[k]: v["sha256"] for k, v in inputs.items() if k in keys and v.get("sha256")}
    return read


def _ingest_body(run_dir: Path, settings: dict):
    def body(tmp: Path, progress=None):
        from beadflow.lab.ingest import IngestSettings, analyse_run, write_run
        from beadflow.units import to_si

        kw = dict(hydrostatic=settings["hydrostatic"], steps_from=settings["steps_from"],
                  drift_tolerance=settings["drift_tolerance"], skip_bad_lines=settings["skip_bad_lines"])
        if settings["settle"]:
            kw["settle"] = to_si(settings["settle"], "[time]", key="ingest.settle")
        extra = {}
        if progress is not None and _accepts(analyse_run, "monitor"):  # reading each log (bytes), then the steps
            extra["monitor"] = lambda task, done, total: progress(done, total, task)
        write_run(analyse_run(run_dir, IngestSettings(**kw), **extra), tmp)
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
                            _ingest_body(run, s["ingest"]), read=_ingest_read(run), warm=INGEST_WARM))
    rigid = [ingest_out[_run_name(r)] for r in pl.rigid_runs]
    flexible = [ingest_out[_run_name(r)] for r in pl.flexible_runs]
    fit_out = proc / "fit"
    params = {t: s[t] for t in STAGE_TABLES["fit"] if t != "solver" or bodies.fit_takes_rtol()}
    stages.append(Stage("fit", "fit", rigid, params, fit_out, bodies.fit_body(rigid, s)))
    predicted = []
    targets = [(d, "flexible") for d in flexible] + ([(d, "rigid") for d in rigid] if s["predict"]["rigid"] else [])
    for d, kind in targets:
        out = proc / "predict" / d.name
        predicted.append(out)
        params = {t: s[t] for t in STAGE_TABLES["predict"]}
        stages.append(Stage(f"predict:{d.name}", "predict", [fit_out, d], params, out,
                            bodies.predict_body(fit_out, d, kind, s), warm=PREDICT_WARM))
    report_out = pl.reports / s["campaign"]["name"]
    params = {t: s[t] for t in STAGE_TABLES["report"]}
    stages.append(Stage("report", "report", [pl.path, *ingest_out.values(), fit_out, *predicted], params, report_out,
                        bodies.report_body(pl, ingest_out, fit_out, predicted)))
    return stages


def run(path=None, *, force=False, only=None, say=print, progress=None, wait: float = WAIT) -> list[StageReport]:
    """Run the campaign of ``pipeline.toml``: the stages that are stale, or ``only`` one kind or stage
    and what depends on it.

    Nothing under ``campaign.raw`` is written (for the whole run); every output folder is checked
    before the first stage; a second run in the same project waits up to ``wait`` seconds.
    """
    pl = load(path)
    stages = build_stages(pl)
    known = {st.kind for st in stages} | {st.name for st in stages}
    if only is not None and only not in known:
        from beadflow.errors import OptionError

        raise OptionError("--only", only, sorted(known))
    with fileio.protected(pl.raw, *pl.rigid_runs, *pl.flexible_runs):
        for folder in (pl.processed, pl.reports / pl.settings["campaign"]["name"]):
            fileio.check_raw(folder, convention=False)
            fileio.claim_dir(folder, "output folder of the pipeline")
            fileio.check_links(folder, pl.root)
        fileio.probe_writable(pl.processed)
        lock = Lock(pl.processed / "pipeline.lock.json")
        check_outputs(stages, lock, pl.root, force=force, only=only)  # all before the first byte
        fileio.own_dir(pl.processed, "output folder of the pipeline")
        with run_lock(pl.processed, wait=wait, say=say):
            lock = Lock(pl.processed / "pipeline.lock.json")  # as the run before this one left it
            check_outputs(stages, lock, pl.root, force=force, only=only)
            return execute(stages, lock, pl.root, force=force, only=only, say=say, progress=progress)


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


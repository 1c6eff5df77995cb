"""The lab pipeline: ``pipeline.toml`` -> ingest -> fit -> predict -> report, each stage cached.

A stage is skipped when the content hash of its inputs (file bytes), its settings and the package
version equal those recorded in ``<processed>/pipeline.lock.json`` and its outputs are intact; each
stage writes its outputs into a temporary folder that replaces the old one only when complete, and
the lock is updated after that, so an interrupted run loses at most the stage it was in.

``pipeline.toml`` is a plain TOML file with one table per stage, so it is also a valid DVC params
file (``dvc.yaml`` can list ``params: [fit.seed, solver.rtol]`` and ``deps: [data/raw/example]``).
"""
from __future__ import annotations

import hashlib
import json
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from beadflow.errors import InputError
from beadflow.fileio import atomic_dir, sha256_bytes, sha256_file, write_json
from beadflow.provenance import package_version

STAGES = ("ingest", "fit", "predict", "report")

#: table -> key -> (type, default, allowed or None, help). ``None`` default: required.
SCHEMA: dict[str, dict[str, tuple]] = {
    "campaign": {
        "name": (str, "campaign", None, "a name for the campaign (report title, output folder)"),
        "raw": (str, None, None, "folder holding the run folders, relative to pipeline.toml"),
        "processed": (str, "data/processed", None, "folder for stage outputs, relative to pipeline.toml"),
        "reports": (str, "reports", None, "folder for the report, relative to pipeline.toml"),
    },
    "runs": {
        "rigid": (list, None, None, "run folders (under campaign.raw) in a rigid tube: the fit uses them"),
        "flexible": (list, [], None, "run folders in an elastic sleeve: predicted from the fit"),
    },
    "ingest": {
        "settle": (str, "", None, "time left out after each pressure change, e.g. '10 s' ('' = run.toml's)"),
        "hydrostatic": (bool, True, None, "add the reservoir head to the controller pressure"),
        "steps_from": (str, "auto", ("auto", "target", "read"), "where the pressure steps are found"),
        "drift_tolerance": (float, 0.02, None, "relative change of flow within a window that marks it not steady"),
        "skip_bad_lines": (bool, False, None, "count unreadable balance lines instead of stopping"),
    },
    "fit": {
        "all_steps": (bool, False, None, "use steps flagged not steady too"),
        "posterior": (bool, False, None, "also sample the posterior with emcee (slow)"),
        "seed": (int, 1, None, "seed of the posterior sampler"),
    },
    "predict": {
        "band_samples": (int, 200, None, "parameter samples for the prediction band"),
        "grid_points": (int, 120, None, "points of the dense predicted curve"),
        "seed": (int, 2, None, "seed of the band's parameter samples"),
        "rigid": (bool, True, None, "also predict the rigid runs' curves"),
    },
    "solver": {
        "rtol": (float, 1e-8, None, "requested relative accuracy of each flow rate"),
    },
    "effects": {
        "tolerance": (float, 1e-3, None, "relative change of Q below which 'auto' leaves an effect out"),
        "wall_compliance": (str, "auto", ("auto", "on", "off"), "elastic sleeve vs rigid tube"),
        "gravity": (str, "auto", ("auto", "on", "off"), "the bed's own weight"),
        "bending": (str, "auto", ("auto", "on", "off"), "membrane bending at the collars"),
        "coupling": (str, "auto", ("auto", "on", "off"), "chi-phi coupling (full membrane equation)"),
    },
    "report": {
        "title": (str, "", None, "report title ('' = the campaign name)"),
        "pdf": (bool, True, None, "also write a PDF of the figures"),
        "map_resolution": (int, 60, None, "points per axis of the regime map in the report"),
    },
}

#: settings that each stage depends on (its cache key includes exactly these tables)
STAGE_TABLES = {
    "ingest": ("ingest",),
    "fit": ("fit", "solver", "effects"),
    "predict": ("predict", "solver", "effects"),
    "report": ("report", "campaign", "runs", "effects", "solver"),
}


@dataclass
class Pipeline:
    """A validated ``pipeline.toml``: settings by table, and resolved paths."""

    path: Path
    settings: dict
    text: bytes

    @property
    def root(self) -> Path:
        return self.path.parent

    def dir(self, key: str) -> Path:
        return (self.root / self.settings["campaign"][key]).resolve()

    @property
    def raw(self) -> Path:
        return self.dir("raw")

    @property
    def processed(self) -> Path:
        return self.dir("processed")

    @property
    def reports(self) -> Path:
        return self.dir("reports")

    @property
    def rigid_runs(self) -> list[Path]:
        return [self.raw / r for r in self.settings["runs"]["rigid"]]

    @property
    def flexible_runs(self) -> list[Path]:
        return [self.raw / r for r in self.settings["runs"]["flexible"]]

    @property
    def sha256(self) -> str:
        return sha256_bytes(self.text)

    def table(self, name) -> dict:
        return dict(self.settings[name])


def default_pipeline_path() -> Path:
    """``./pipeline.toml``, else the repository's own (for an editable install run from elsewhere)."""
    here = Path.cwd() / "pipeline.toml"
    if here.exists():
        return here
    repo = Path(__file__).resolve().parents[2] / "pipeline.toml"
    if repo.exists():
        return repo
    raise InputError("no pipeline.toml here; give its path: beadflow run PATH/pipeline.toml")


def load(path=None) -> Pipeline:
    """Read and validate ``pipeline.toml``: unknown tables or keys, wrong types and missing runs are refused."""
    path = Path(path) if path is not None else default_pipeline_path()
    if path.is_dir():
        path = path / "pipeline.toml"
    if not path.exists():
        raise InputError("no such file", path=path)
    text = path.read_bytes()
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid TOML ({exc})", path=path) from None
    settings = {}
    for table in data:
        if table not in SCHEMA:
            raise InputError(f"unknown table [{table}]; allowed: {', '.join(SCHEMA)}", path=path, key=table)
    for table, keys in SCHEMA.items():
        given = data.get(table, {})
        if not isinstance(given, dict):
            raise InputError(f"[{table}] must be a table", path=path, key=table)
        for key in given:
            if key not in keys:
                raise InputError(f"unknown key; allowed in [{table}]: {', '.join(keys)}", path=path, key=f"{table}.{key}")
        out = {}
        for key, (typ, default, allowed, _help) in keys.items():
            if key not in given:
                if default is None:
                    raise InputError(f"missing; {keys[key][3]}", path=path, key=f"{table}.{key}")
                out[key] = default
                continue
            value = given[key]
            if typ is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if not isinstance(value, typ) or (typ is int and isinstance(value, bool)):
                raise InputError(f"must be {_type_name(typ)}, got {value!r}", path=path, key=f"{table}.{key}")
            if allowed is not None and value not in allowed:
                raise InputError(f"{value!r} is not allowed; allowed: {', '.join(allowed)}", path=path, key=f"{table}.{key}")
            if typ is list and not all(isinstance(v, str) and v for v in value):
                raise InputError("must be a list of run folder names", path=path, key=f"{table}.{key}")
            out[key] = value
        settings[table] = out
    pl = Pipeline(path.resolve(), settings, text)
    _check(pl)
    return pl


def _type_name(t) -> str:
    return {str: "a string", bool: "true or false", int: "an integer", float: "a number", list: "a list"}[t]


def _check(pl: Pipeline):
    s = pl.settings
    if not s["runs"]["rigid"]:
        raise InputError("needs at least one rigid run to fit", path=pl.path, key="runs.rigid")
    names = s["runs"]["rigid"] + s["runs"]["flexible"]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"run {dup[0]!r} is listed twice", path=pl.path, key="runs")
    if not pl.raw.is_dir():
        raise InputError(f"no such folder: {pl.raw}", path=pl.path, key="campaign.raw")
    for group in ("rigid", "flexible"):
        for name in s["runs"][group]:
            run = pl.raw / name
            if not (run / "run.toml").exists():
                raise InputError(f"no run folder with a run.toml at {run}", path=pl.path, key=f"runs.{group}")
    if not 0 < s["effects"]["tolerance"] < 1:
        raise InputError("must be in (0, 1)", path=pl.path, key="effects.tolerance")
    if not 1e-13 <= s["solver"]["rtol"] < 1:
        raise InputError("must be in [1e-13, 1)", path=pl.path, key="solver.rtol")
    for key in ("band_samples", "grid_points"):
        if s["predict"][key] < 2:
            raise InputError("must be at least 2", path=pl.path, key=f"predict.{key}")
    if s["report"]["map_resolution"] < 4:
        raise InputError("must be at least 4", path=pl.path, key="report.map_resolution")
    if s["ingest"]["settle"]:
        from beadflow.units import to_si

        to_si(s["ingest"]["settle"], "[time]", key="ingest.settle", path=pl.path)
    if pl.processed == pl.raw or pl.raw in pl.processed.parents:
        raise InputError("outputs may not go under the raw data folder", path=pl.path, key="campaign.processed")


# ------------------------------------------------------------------------------------------- stages
@dataclass
class Stage:
    """A unit of work: its inputs (files), settings, output folder, and the function that fills it."""

    name: str
    kind: str
    inputs: list
    params: dict
    out: Path
    body: Callable[[Path], None]
    after: list = field(default_factory=list)

    def key(self, input_hashes: dict) -> str:
        blob = json.dumps({"stage": self.name, "inputs": input_hashes, "params": self.params,
                           "version": package_version()}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()


def _files_of(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file() and not p.name.startswith("."))


class Lock:
    """``pipeline.lock.json``: per stage, the key, input hashes, settings and output hashes last run."""

    def __init__(self, path: Path):
        self.path = path
        try:
            self.data = json.loads(path.read_text()) if path.exists() else {}
        except (json.JSONDecodeError, OSError):
            self.data = {}  # a damaged lock only costs a rerun

    def get(self, name):
        return self.data.get(name)

    def set(self, name, entry):
        self.data[name] = entry
        write_json(self.path, self.data, sort_keys=True)


def _hash_inputs(stage: Stage, base: Path) -> dict:
    out = {}
    for f in stage.inputs:
        f = Path(f)
        files = _files_of(f) if f.is_dir() else [f]
        for p in files:
            if not p.exists():
                raise InputError(f"input of stage {stage.name} is missing (run the stages before it)", path=p)
            out[_rel(p, base)] = sha256_file(p)
    return out


def _rel(p: Path, base: Path) -> str:
    try:
        return str(Path(p).resolve().relative_to(base))
    except ValueError:
        return str(Path(p).resolve())


def staleness(stage: Stage, lock: Lock, base: Path) -> tuple[bool, list[str], dict]:
    """Whether ``stage`` must run, the reasons, and its current input hashes."""
    try:
        inputs = _hash_inputs(stage, base)
    except InputError:
        return True, ["its inputs do not exist yet"], {}
    entry = lock.get(stage.name)
    if entry is None:
        return True, ["never run"], inputs
    reasons = []
    if entry.get("version") != package_version():
        reasons.append(f"package version changed ({entry.get('version')} -> {package_version()})")
    old_in = entry.get("inputs", {})
    changed = sorted(k for k in inputs if old_in.get(k) != inputs[k] and k in old_in)
    added = sorted(set(inputs) - set(old_in))
    removed = sorted(set(old_in) - set(inputs))
    if changed:
        reasons.append("input changed: " + ", ".join(changed[:5]) + (" ..." if len(changed) > 5 else ""))
    if added:
        reasons.append("new input: " + ", ".join(added[:5]))
    if removed:
        reasons.append("input gone: " + ", ".join(removed[:5]))
    old_p = entry.get("params", {})
    diff = sorted(_flat_diff(old_p, stage.params))
    if diff:
        reasons.append("settings changed: " + ", ".join(diff))
    outs = entry.get("outputs", {})
    if not stage.out.exists() or not outs:
        reasons.append("outputs missing")
    else:
        now = {_rel(p, base): sha256_file(p) for p in _files_of(stage.out)}
        if now != outs:
            reasons.append("outputs modified or incomplete")
    return bool(reasons), reasons, inputs


def _remove_leftovers(out: Path) -> None:
    """Delete temporary folders an interrupted run of this stage left beside its output."""
    import shutil

    if out.parent.is_dir():
        for p in out.parent.glob(f".{out.name}.*.tmp"):
            shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)


def _flat_diff(a: dict, b: dict, prefix="") -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _flat_diff(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k}")
    return out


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
    from beadflow import stages as bodies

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

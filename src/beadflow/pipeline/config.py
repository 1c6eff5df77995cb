"""``pipeline.toml``: its schema (derived from the model's effects table), reading and validation.

``pipeline.toml`` is a plain TOML file with one table per stage, so it is also a valid DVC params
file (``dvc.yaml`` can list ``params: [fit.seed, solver.rtol]`` and ``deps: [data/raw/example]``).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from beadflow.errors import InputError
from beadflow.fileio import sha256_bytes
from beadflow.tomlread import TomlReader, parse, read_toml_text
from beadflow.model.options import EFFECTS, SETTINGS
from beadflow.report.format import unit_schema


STAGES = ("ingest", "fit", "predict", "report")
#: Longest ``[ingest] settle``, s (a day: a window starts that long after each pressure change at most).
MAX_SETTLE_S = 86400.0


#: table -> key -> (type, default, allowed or None, help). ``None`` default: required.
SCHEMA: dict[str, dict[str, tuple]] = {
    "campaign": {
        "name": (str, None, None, "a name for the campaign (report title, its folder under campaign.reports)"),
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
        "permeability": (bool, False, None, "also fit a factor on the permeability prefactor k_bar to the "
                         "within-step relaxations (beadflow fit --transient; slow)"),
        "law": (str, "mackenzie", ("mackenzie", "power", "power-both"), "the closure fitted: the paper's, or also the "
                "stiffness exponent n of M = (4/9) phi^-n (power), and the permeability exponent m of k = phi^m (power-both)"),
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
        **{name: (str, "auto", SETTINGS, what) for name, what in EFFECTS.items()},
    },
    "report": {
        "title": (str, "", None, "report title ('' = the campaign name)"),
        "pdf": (bool, True, None, "also write a PDF of the report (same text, tables and figures as the HTML)"),
        "map_resolution": (int, 60, None, "points per axis of the regime map in the report"),
        **unit_schema(),  # flow_unit, pressure_unit, modulus_unit (checked with pint)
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
    repo = Path(__file__).resolve().parents[3] / "pipeline.toml"
    if repo.exists():
        return repo
    raise InputError("no pipeline.toml here; give its path: beadflow run PATH/pipeline.toml")


def load(path=None) -> Pipeline:
    """Read and validate ``pipeline.toml``: unknown tables or keys, wrong types and missing runs are refused."""
    path = Path(path) if path is not None else default_pipeline_path()
    if path.is_dir():
        path = path / "pipeline.toml"
    text = read_toml_text(path)
    reader = TomlReader(parse(text, path), path, {t: list(keys) for t, keys in SCHEMA.items()}, text=text,
                        check_tables=False)
    data = reader.data
    settings = {}
    for table in data:
        if table not in SCHEMA:
            raise reader.error(f"unknown table [{table}]; allowed: {', '.join(SCHEMA)}", table)
    for table, keys in SCHEMA.items():
        given = data.get(table, {})
        if not isinstance(given, dict):
            raise reader.error(f"[{table}] must be a table", table)
        for key in given:
            if key not in keys:
                raise reader.error(f"unknown key; allowed in [{table}]: {', '.join(keys)}", f"{table}.{key}")
        out = {}
        for key, (typ, default, allowed, _help) in keys.items():
            where = f"{table}.{key}"
            if key not in given:
                if default is None:
                    raise reader.error(f"missing; {keys[key][3]}", where)
                out[key] = default
                continue
            value = given[key]
            if typ is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if not isinstance(value, typ) or (typ is int and isinstance(value, bool)):
                raise reader.error(f"must be {_type_name(typ)}, got {value!r}", where)
            if allowed is not None and value not in allowed:
                raise reader.error(f"{value!r} is not allowed; allowed: {', '.join(allowed)}", where)
            if typ is list and not all(isinstance(v, str) and v for v in value):
                raise reader.error("must be a list of run folder names", where)
            out[key] = value
        settings[table] = out
    pl = Pipeline(path.resolve(), settings, text.encode("utf-8"))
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

        settle = to_si(s["ingest"]["settle"], "[time]", key="ingest.settle", path=pl.path)
        if not 0 <= settle <= MAX_SETTLE_S:
            raise InputError(f"must be between 0 s and one day ({MAX_SETTLE_S:g} s), got {settle:g} s",
                             path=pl.path, key="ingest.settle")
    _check_paths(pl)


def _check_paths(pl: Pipeline):
    """Outputs stay inside the project (the folder of pipeline.toml), away from the raw data; the
    campaign's name is one plain folder name."""
    name = pl.settings["campaign"]["name"]
    if (not name.strip() or name in (".", "..") or name.startswith(".") or any(c in name for c in "/\\")
            or any(ord(c) < 32 for c in name)):
        raise InputError(f"{name!r} must be a plain folder name (no '/', '\\', '..', leading dot or control "
                         "characters): the report goes to <reports>/<name>/", path=pl.path, key="campaign.name")
    root, raw = pl.root.resolve(), pl.raw
    outs = {"campaign.processed": pl.processed, "campaign.reports": pl.reports,
            "campaign.name": pl.reports / name}
    for key, out in outs.items():
        if out != root and root not in out.parents:
            raise InputError(f"{out} is outside the project {root}; outputs stay inside the folder of "
                             "pipeline.toml", path=pl.path, key=key)
        if out == raw or raw in out.parents:
            raise InputError(f"{out} is under the raw data folder {raw} (campaign.raw), which is never written",
                             path=pl.path, key=key)
        if out in raw.parents and key != "campaign.reports":
            raise InputError(f"{out} contains the raw data folder {raw} (campaign.raw), which is never written",
                             path=pl.path, key=key)
    proc, reports = pl.processed, pl.reports
    if proc == reports or reports in proc.parents or proc in reports.parents:
        raise InputError(f"campaign.processed ({proc}) and campaign.reports ({reports}) overlap; the stage outputs "
                         "and the report need separate folders (neither inside the other)", path=pl.path,
                         key="campaign.processed")
    runs = pl.settings["runs"]["rigid"] + pl.settings["runs"]["flexible"]
    seen: dict = {}
    for r in runs:
        base = Path(r).name.casefold()
        if base in seen:
            raise InputError(f"runs {seen[base]!r} and {r!r} have the same folder name {Path(r).name!r}, so they would "
                             f"share one stage and one output folder ({proc / 'ingest' / Path(r).name}); rename one "
                             "run folder", path=pl.path, key="runs")
        seen[base] = r
    from beadflow.fileio import raw_root

    for key, out in outs.items():
        if key == "campaign.reports":
            continue
        r = raw_root(out, folder=True)
        if r is not None:
            raise InputError(f"{out} is under or contains the raw data at {r}, which is never written",
                             path=pl.path, key=key)


"""``beadflow ingest``: a run folder's raw logs to per-step flow rates, as the data contract says.

For one run, :func:`analyse_run` reads ``run.toml`` and both logs, aligns the clocks, stitches the
outflow across beaker emptyings, finds the pressure steps, and fits each step's mass-time slope
after the settle time; :func:`write_run` writes ``steps.csv``, ``ingest.json``, a copy of
``run.toml`` and the QC figure ``qc.png`` into a folder that appears whole or not at all.
:func:`ingest` does this for several runs. Nothing under the run folders is ever written.

Numbers a lab can trust: each raw file is read once, and the sha256 recorded (and the ``run.toml``
copied) is of the bytes parsed; a level shift of the balance inside a window (any size the noise lets
a change-point test see, :func:`beadflow.lab.steps.level_shifts`) is split out of the fit and flagged
``level-shift``; balance lines logged twice are left out and named in a warning.
"""
from __future__ import annotations

import datetime as dt
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from beadflow.errors import InputError, OptionError
from beadflow.fileio import atomic_dir, write_bytes, write_json
from beadflow.lab import steps as st
from beadflow.lab.bins import COLUMNS as BIN_COLUMNS
from beadflow.lab.bins import bin_rates
from beadflow.lab.outputs import jsonable, prepare_out_dir
from beadflow.lab.readers import OVERLOAD, STABLE, STATUS_NAMES, BalanceLog, read_balance, read_pressure
from beadflow.lab.scene import Scene, control_characters

#: Columns of ``steps.csv``; the first thirteen are the contract's.
COLUMNS = ("step", "t_start_s", "t_end_s", "p_set_Pa", "p_controller_Pa", "p_hydrostatic_Pa", "p_inlet_Pa",
           "p_inlet_std_Pa", "q_m3_per_s", "q_stderr_m3_per_s", "n_samples", "steady", "flags",
           "t_change_s", "level_m", "q_drift", "n_excluded")
SCHEMA = "beadflow.ingest/1"
STEP_SOURCES = ("auto", "target", "read")
#: Most level shifts split out of one window (more: the window is not steady).
MAX_SHIFTS = 3
#: Line numbers quoted in a warning before "and N more".
QUOTED_LINES = 10


@dataclass(frozen=True)
class IngestSettings:
    """How a run is analysed; ``None`` means: take it from ``run.toml``.

    Attributes
    ----------
    settle : float, optional
        Time excluded after each pressure change, s (default ``[protocol] settle``).
    hydrostatic : bool
        Add the reservoir head to the controller pressure.
    steps_from : {"auto", "target", "read"}
        Where steps are found (``auto``: the target column when it changes).
    pressure_dialect, balance_dialect : str, optional
        Override ``[dialect]`` and detection.
    drift_tolerance : float
        A step whose second-half rate differs from its first-half rate by more than this fraction
        (and by more than three standard errors) is not steady.
    empty_threshold : float
        Fall in mass (kg) between consecutive readings taken as a beaker emptying.
    min_samples : int
        Fewest stable readings for a usable window.
    skip_bad_lines : bool
        Count unreadable balance lines as errors instead of stopping.
    figure : bool
        Write the QC figure.
    shift_z : float
        Level shifts inside a window larger than this many standard errors are split out (flag
        ``level-shift``); ``math.inf`` switches the test off.
    bin_first, bin_ratio : float
        Bins of ``relaxation.csv`` (:mod:`beadflow.lab.bins`): edges ``bin_first * bin_ratio**k`` seconds
        after each change.
    """

    settle: float | None = None
    hydrostatic: bool = True
    steps_from: str = "auto"
    pressure_dialect: str | None = None
    balance_dialect: str | None = None
    drift_tolerance: float = 0.02
    empty_threshold: float = 1e-3
    min_samples: int = st.MIN_SAMPLES
    skip_bad_lines: bool = False
    figure: bool = True
    shift_z: float = st.SHIFT_Z
    bin_first: float = 1.0
    bin_ratio: float = 2.0

    def __post_init__(self):
        if self.steps_from not in STEP_SOURCES:
            raise OptionError("steps_from", self.steps_from, STEP_SOURCES)
        if self.settle is not None and not (self.settle >= 0 and math.isfinite(self.settle)):
            raise OptionError("settle", self.settle, message=f"settle must be >= 0 s, got {self.settle!r}")
        if not (0 < self.drift_tolerance < 1):
            raise OptionError("drift_tolerance", self.drift_tolerance,
                              message=f"drift_tolerance must be in (0, 1), got {self.drift_tolerance!r}")
        if not self.empty_threshold > 0:
            raise OptionError("empty_threshold", self.empty_threshold, message="empty_threshold must be > 0 kg")
        if not (self.bin_first > 0 and math.isfinite(self.bin_first)):
            raise OptionError("bin_first", self.bin_first, message=f"bin_first must be > 0 s, got {self.bin_first!r}")
        if not (self.bin_ratio > 1 and math.isfinite(self.bin_ratio)):
            raise OptionError("bin_ratio", self.bin_ratio, message=f"bin_ratio must be > 1, got {self.bin_ratio!r}")
        if not self.shift_z > 0:
            raise OptionError("shift_z", self.shift_z, message=f"shift_z must be > 0 (inf: off), got {self.shift_z!r}")
        if self.min_samples < 3:
            raise OptionError("min_samples", self.min_samples, message="min_samples must be at least 3")


@dataclass
class RunAnalysis:
    """Everything :func:`analyse_run` found for one run (inputs, intermediate arrays, the table).

    ``inputs`` maps ``"run.toml"``, ``"pressure"`` and ``"balance"`` to the sha256 of the bytes that were
    parsed (each file is read once), for provenance and cache keys.
    """

    scene: Scene
    settings: dict
    pressure: object
    balance: object
    t_balance: np.ndarray
    stitched: st.Stitched
    level: np.ndarray
    steps: st.Steps
    table: pd.DataFrame
    diagnostics: list
    fits: list
    warnings: list = field(default_factory=list)
    inputs: dict = field(default_factory=dict)
    bins: pd.DataFrame | None = None


def analyse_run(run, settings: IngestSettings | None = None, *, monitor=None) -> RunAnalysis:
    """Analyse one run folder (or a loaded :class:`Scene`) without writing anything.

    Each raw file is read once; the hashes in :attr:`RunAnalysis.inputs` are of the bytes parsed.

    Parameters
    ----------
    run : path-like or Scene
    settings : IngestSettings, optional
    monitor : callable, optional
        Progress of long work, called as ``monitor(task, done, total)``: ``"<run id>: reading <file>"``
        in bytes, ``"<run id>: steps"`` in steps.

    Raises
    ------
    InputError
        Bad metadata, unreadable logs, clocks that do not overlap, or no steps.
    """
    settings = settings or IngestSettings()
    scene = run if isinstance(run, Scene) else Scene.load(run)
    warnings = [f"unknown table [{t}] in run.toml ignored" for t in scene.extra_tables]
    settle = scene.settle if settings.settle is None else settings.settle
    pressure = read_pressure(scene, settings.pressure_dialect, progress=_task(monitor, scene, scene.pressure_file))
    balance = read_balance(scene, settings.balance_dialect, skip_bad_lines=settings.skip_bad_lines,
                           progress=_task(monitor, scene, scene.balance_file))
    warnings += [n for n in (pressure.note(), balance.note()) if n]  # corrupt samples left out, by line
    balance, note = drop_duplicates(balance)
    if note:
        warnings.append(note)
    tb = align_balance(balance, scene)
    _check_overlap(pressure.t, tb, scene)
    back = np.flatnonzero(np.diff(tb) < 0)
    if back.size:
        raise InputError("time stamps go backwards (clock changed while logging?)", path=balance.path,
                         line=int(balance.line[back[0] + 1]))
    usable = (balance.status == STABLE) & np.isfinite(balance.mass)
    if not usable.any():
        raise InputError("no stable balance readings", path=balance.path)
    stitched = st.stitch(tb, balance.mass, usable, threshold=settings.empty_threshold)
    if settings.hydrostatic:
        level = st.reservoir_level(pressure.t, tb, stitched.cumulative, level0=scene.level0,
                                   area=scene.reservoir_area, rho=scene.rho, refilled=scene.refilled)
    else:
        level = np.zeros_like(pressure.t)
    steps = st.find_steps(pressure.t, pressure.read, pressure.target, min_step=scene.min_step,
                          source=settings.steps_from, path=pressure.path)
    rows, diags, fits = [], [], []
    for k in range(len(steps)):
        row, diag, fit = _analyse_step(k, steps, pressure, balance, tb, stitched, level, scene, settle, settings)
        rows.append(row)
        diags.append(diag)
        fits.append(fit)
        if monitor is not None:
            monitor(f"{scene.run_id}: steps", k + 1, len(steps))
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    bins = pd.DataFrame(bin_rates(steps, tb, balance.mass, stitched, balance.status == OVERLOAD, scene.rho,
                                  first=settings.bin_first, ratio=settings.bin_ratio), columns=list(BIN_COLUMNS))
    if not np.isfinite(table["q_m3_per_s"]).any():
        raise InputError(f"no balance readings fall in any step window (windows start {settle:g} s after each "
                         f"change); check [clock] and [protocol] settle", path=scene.source, key="clock.pressure_start")
    warnings += dropped_steps(table, diags, scene, settings)
    if stitched.glitches:
        warnings.append(f"{stitched.glitches} isolated balance readings left out as glitches")
    shifted = [d["step"] for d in diags if d["level_shifts"]]
    if shifted:
        warnings.append(f"{balance.path.name}: level shifts inside the window of step(s) "
                        f"{', '.join(map(str, shifted))} split out (flag level-shift); see ingest.json steps")
    used = dict(asdict(settings), settle=settle, min_step_Pa=scene.min_step, min_window_s=scene.min_window,
                steps_source=steps.source)
    inputs = {"run.toml": scene.source_sha256, "pressure": pressure.sha256, "balance": balance.sha256}
    return RunAnalysis(scene=scene, settings=used, pressure=pressure, balance=balance, t_balance=tb,
                       stitched=stitched, level=level, steps=steps, table=table, diagnostics=diags, fits=fits,
                       warnings=warnings, inputs=inputs, bins=bins)


def dropped_steps(table: pd.DataFrame, diags: list, scene: Scene, settings: IngestSettings) -> list[str]:
    """One line per step that is not steady (so left out of a fit): the step, why, and what to change."""
    out = []
    for row, diag in zip(table.itertuples(), diags):
        if row.steady:
            continue
        flags = set(str(row.flags).split(";")) if isinstance(row.flags, str) else set()
        why, change = [], []
        if "too-short" in flags:
            why.append(f"too short: its window is {row.t_end_s - row.t_start_s:.3g} s with {int(row.n_samples)} stable "
                       f"readings (needs {scene.min_window:g} s and {settings.min_samples})")
            change.append("hold the step longer, or shorten the settle time (--settle, [protocol] settle) or "
                          "[protocol] min_window")
        if "no-balance-data" in flags:
            why.append("no stable balance readings in its window")
            change.append("check that the balance log covers the step ([clock] offsets) and that the balance "
                          "was stable")
        if "drifting" in flags:
            why.append(f"drifting: the second half's flow differs from the first's by {abs(row.q_drift):.2%} (more "
                       f"than --drift-tolerance {settings.drift_tolerance:g} and three standard errors)")
            change.append("hold the step longer so the flow settles, or raise --drift-tolerance ([ingest] "
                          "drift_tolerance in pipeline.toml) if the drift is expected")
        if len(diag.get("level_shifts", [])) > MAX_SHIFTS:
            why.append(f"more than {MAX_SHIFTS} level shifts in its window")
            change.append("look for bumps of the balance or the beaker in that window")
        out.append(f"step {int(row.step)} (set pressure {row.p_set_Pa:.4g} Pa) is not steady and is left out of a "
                   f"fit: {'; '.join(why) or row.flags}. To keep it: {'; or '.join(change) or 'see steps.csv flags'}.")
    return out


def _task(monitor, scene, name):
    if monitor is None:
        return None
    task = f"{scene.run_id}: reading {name}"
    return lambda done, total: monitor(task, done, total)


def drop_duplicates(balance: BalanceLog) -> tuple[BalanceLog, str | None]:
    """Leave out balance lines that repeat the line before (same time stamp, reading and status), as a
    logger that sends a line twice writes them; returns the log and a warning naming the lines (None if
    there were none). Lines with the time stamp of the line before but another reading are kept and
    reported too."""
    same_t = np.diff(balance.time) == 0
    if not same_t.any():
        return balance, None
    m = balance.mass
    same_m = (m[1:] == m[:-1]) | (np.isnan(m[1:]) & np.isnan(m[:-1]))
    dup = same_t & same_m & (balance.status[1:] == balance.status[:-1])
    clash = same_t & ~dup
    notes = []
    name = balance.path.name
    if dup.any():
        lines = balance.line[1:][dup]
        notes.append(f"{name}: {len(lines)} duplicated line{'s' if len(lines) > 1 else ''} (the same time stamp and "
                     f"reading as the line before) left out: line{'s' if len(lines) > 1 else ''} {_quote(lines)}")
    if clash.any():
        lines = balance.line[1:][clash]
        notes.append(f"{name}: {len(lines)} line{'s' if len(lines) > 1 else ''} with the time stamp of the line before "
                     f"but another reading (kept): {_quote(lines)}")
    if not dup.any():
        return balance, "; ".join(notes)
    keep = np.concatenate([[True], ~dup])
    kept = BalanceLog(path=balance.path, dialect=balance.dialect, encoding=balance.encoding, time=balance.time[keep],
                      mass=balance.mass[keep], status=balance.status[keep], line=balance.line[keep],
                      origin=balance.origin, sha256=balance.sha256, size=balance.size)
    return kept, "; ".join(notes)


def _quote(lines) -> str:
    shown = ", ".join(str(int(x)) for x in lines[:QUOTED_LINES])
    return shown + (f" and {len(lines) - QUOTED_LINES} more" if len(lines) > QUOTED_LINES else "")


def align_balance(balance, scene: Scene) -> np.ndarray:
    """Balance time stamps on the pressure clock (s since the export's ``Time [s] = 0``), from ``[clock]``."""
    return st.align_clock(balance.time, balance.origin, pressure_start=scene.pressure_start,
                          balance_start=scene.balance_start, offset=scene.balance_offset, path=scene.source)


def _check_overlap(tp, tb, scene):
    lo, hi = max(tp[0], tb[0]), min(tp[-1], tb[-1])
    if hi > lo:
        return

    def clock(s):
        return (scene.pressure_start + dt.timedelta(seconds=float(s))).isoformat(sep=" ", timespec="seconds")

    raise InputError(f"the balance log ({clock(tb[0])} to {clock(tb[-1])}) and the pressure log ({clock(tp[0])} "
                     f"to {clock(tp[-1])}) do not overlap; check clock.pressure_start and clock.balance_offset",
                     path=scene.source, key="clock.pressure_start")


def _analyse_step(k, steps, pressure, balance, tb, stitched, level, scene, settle, settings):
    t_change, t_end = float(steps.t_change[k]), float(steps.t_stop[k])
    t_start = t_change + settle
    a = max(int(steps.start[k]), int(np.searchsorted(pressure.t, t_start, "left")))
    b = int(steps.stop[k])
    head = scene.head_pressure(level[a:b]) if b > a else np.zeros(0)
    p_read = pressure.read[a:b]
    inlet = p_read + head
    i0, i1 = np.searchsorted(tb, t_start, "left"), np.searchsorted(tb, t_end, "left")
    seg = stitched.segment[i0:i1]
    use = seg >= 0
    tt, mm, ss = tb[i0:i1][use], balance.mass[i0:i1][use], seg[use]
    n = int(use.sum())
    flags = []
    fit = None
    q = se = drift = np.nan
    duration = t_end - t_start
    if duration < scene.min_window or n < settings.min_samples:
        flags.append("too-short")
    shifts = []
    if n >= 3 and n > len(np.unique(ss)) + 1:
        fit = st.fit_rate(tt, mm, ss)
        while len(shifts) <= MAX_SHIFTS:
            found = st.level_shifts(tt, mm, fit, ss, z=settings.shift_z) if math.isfinite(settings.shift_z) else []
            if not found:
                break
            shifts.append({k: v for k, v in found[0].items() if k != "labels"})
            ss = found[0]["labels"]
            fit = st.fit_rate(tt, mm, ss)
        if shifts:
            flags.append("level-shift")
        q, se = fit.slope / scene.rho, fit.stderr / scene.rho
        drift = _drift(tt, mm, ss, fit, settings)
        if np.isfinite(drift["drift"]) and drift["significant"] and abs(drift["drift"]) > settings.drift_tolerance:
            flags.append("drifting")
        drift = drift["drift"]
    else:
        flags.append("no-balance-data")
    if stitched.emptied(seg[use], t_start, t_end):
        flags.append("beaker-emptied")
    status = balance.status[i0:i1]
    if np.any(status == OVERLOAD):
        flags.append("overload")
    steady = not ({"too-short", "no-balance-data", "drifting"} & set(flags)) and len(shifts) <= MAX_SHIFTS
    mean = (lambda x: float(np.mean(x)) if len(x) else np.nan)
    row = dict(step=k + 1, t_start_s=t_start, t_end_s=t_end, p_set_Pa=float(steps.p_set[k]),
               p_controller_Pa=mean(p_read), p_hydrostatic_Pa=mean(head), p_inlet_Pa=mean(inlet),
               p_inlet_std_Pa=float(np.std(inlet)) if len(inlet) else np.nan, q_m3_per_s=q, q_stderr_m3_per_s=se,
               n_samples=n, steady=steady, flags=";".join(flags), t_change_s=t_change,
               level_m=mean(level[a:b]) if settings.hydrostatic else np.nan, q_drift=drift,
               n_excluded=int(i1 - i0 - n))
    counts = {name: int(np.sum(status == code)) for code, name in enumerate(STATUS_NAMES)}
    diag = dict(step=k + 1, t_change_s=t_change, window_s=[t_start, t_end], n_pressure_samples=b - a,
                balance_lines=counts, used=n, segments=int(len(np.unique(ss))),
                mass_rate_kg_per_s=fit.slope if fit else None, mass_rate_stderr_kg_per_s=fit.stderr if fit else None,
                residual_scale_kg=fit.scale if fit else None, residual_lag1=fit.rho if fit else None,
                q_drift=drift, level_shifts=[{"t_s": x["t_s"], "size_kg": x["size_kg"], "z": x["z"],
                                              "line": int(balance.line[i0:i1][use][x["index"]])} for x in shifts],
                flags=flags)
    return row, diag, fit


def _drift(t, m, seg, fit, settings):
    mid = 0.5 * (t[0] + t[-1])
    first, second = t < mid, t >= mid
    if first.sum() < 5 or second.sum() < 5:
        return {"drift": np.nan, "significant": False}
    f1 = st.fit_rate(t[first], m[first], seg[first])
    f2 = st.fit_rate(t[second], m[second], seg[second])
    diff = f2.slope - f1.slope
    return {"drift": diff / abs(fit.slope) if fit.slope else np.nan,
            "significant": abs(diff) > 3.0 * math.hypot(f1.stderr, f2.stderr)}


# ------------------------------------------------------------------------------------------ writing
def write_run(analysis: RunAnalysis, out_dir, *, monitor=None) -> Path:
    """Write the outputs of one analysed run into ``out_dir`` (replaced as a whole, atomically).

    The copied ``run.toml`` and the hashes in ``ingest.json`` are those of the bytes the analysis
    parsed, whatever the raw files hold by now."""
    out_dir = Path(out_dir)
    _check_out_dir(out_dir, [analysis.scene.run_dir])
    scene = analysis.scene
    source = scene.source_bytes if scene.source_bytes is not None else scene.source.read_bytes()
    with atomic_dir(out_dir) as tmp:
        analysis.table.to_csv(tmp / "steps.csv", index=False)
        if analysis.bins is not None:
            analysis.bins.to_csv(tmp / "relaxation.csv", index=False)
        write_bytes(tmp / "run.toml", source)  # the bytes parsed, not the file as it is now
        if analysis.settings["figure"]:
            from beadflow.lab.qc import qc_figure

            if monitor is not None:
                monitor(f"{scene.run_id}: figure", 0, 1)
            qc_figure(analysis, tmp / "qc.png")
            if monitor is not None:
                monitor(f"{scene.run_id}: figure", 1, 1)
        write_json(tmp / "ingest.json", jsonable(_provenance(analysis)))
    return out_dir


def _provenance(a: RunAnalysis) -> dict:
    from beadflow._version import __version__

    s = a.scene
    sha = a.inputs or {}
    return {
        "schema": SCHEMA,
        "beadflow_version": __version__,
        "created_utc": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "run": {"id": s.run_id, "wall": s.wall, "date": s.date, "source": str(s.run_dir)},
        "inputs": {
            "run.toml": {"file": s.source.name, "sha256": sha.get("run.toml") or s.source_sha256},
            "pressure": {"file": s.pressure_file, "sha256": sha.get("pressure") or a.pressure.sha256,
                         "bytes": a.pressure.size, "dialect": a.pressure.dialect,
                         "encoding": a.pressure.encoding, "columns": a.pressure.columns, "samples": len(a.pressure.t)},
            "balance": {"file": s.balance_file, "sha256": sha.get("balance") or a.balance.sha256,
                        "bytes": a.balance.size, "dialect": a.balance.dialect,
                        "encoding": a.balance.encoding, "lines": a.balance.counts()},
        },
        "settings": a.settings,
        "scene_si": s.describe(),
        "clock": {"pressure_start": s.pressure_start.isoformat(), "balance_offset_s": s.balance_offset,
                  "overlap_s": [max(a.pressure.t[0], a.t_balance[0]), min(a.pressure.t[-1], a.t_balance[-1])]},
        "emptyings": a.stitched.events,
        "steps": a.diagnostics,
        "warnings": a.warnings,
        "outputs": ["steps.csv", "ingest.json", "run.toml"] + (["relaxation.csv"] if a.bins is not None else [])
        + (["qc.png"] if a.settings["figure"] else []),
    }


def _check_out_dir(out_dir: Path, run_dirs) -> None:
    prepare_out_dir(out_dir, "ingest.json", "ingest output", run_dirs, input_kind="run")


def ingest(run_dirs, out_dir, settings: IngestSettings | None = None, *, progress=None, monitor=None) -> list[Path]:
    """Ingest one or several runs.

    One run writes into ``out_dir`` itself; several write ``out_dir/<run id>/`` each. All
    ``run.toml`` files are checked before any log is read, and each output folder appears whole.

    Parameters
    ----------
    run_dirs : path-like or sequence of path-like
        Run folders (each with a ``run.toml``).
    out_dir : path-like
        Output folder.
    settings : IngestSettings, optional
    progress : callable, optional
        Called as ``progress(run_dir)`` after each run.
    monitor : callable, optional
        Progress inside a run, ``monitor(task, done, total)`` (see :func:`analyse_run`; also
        ``"<run id>: figure"``).

    Returns
    -------
    list of Path
        The output folder of each run.
    """
    if isinstance(run_dirs, (str, Path)):
        run_dirs = [run_dirs]
    run_dirs = [Path(r) for r in run_dirs]
    if not run_dirs:
        raise InputError("no run folders given")
    settings = settings or IngestSettings()
    scenes = []
    for r in run_dirs:
        if not r.exists():
            raise InputError("no such run folder", path=r)
        if not r.is_dir():
            raise InputError("not a folder (give the run folder holding run.toml)", path=r)
        scenes.append(Scene.load(r))
    out_dir = Path(out_dir)
    if len(scenes) == 1:
        targets = [out_dir]
    else:
        ids = [s.run_id for s in scenes]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise InputError(f"several runs have the id {dup[0]!r}; run ids must differ to share an --out folder",
                             key="run.id")
        names = [folder_name(i) for i in ids]
        for name in set(names):
            same = [i for i, n in zip(ids, names) if n.casefold() == name.casefold()]
            if len(same) > 1:
                raise InputError(f"the run ids {', '.join(map(repr, same))} would share the output folder "
                                 f"{name!r}; make them differ in letters or digits", key="run.id")
        targets = [out_dir / n for n in names]
    for target in targets:
        _check_out_dir(target, run_dirs)
    written = []
    for scene, target in zip(scenes, targets):
        analysis = analyse_run(scene, settings, monitor=monitor)
        written.append(write_run(analysis, target, monitor=monitor))
        if progress is not None:
            progress(scene.run_dir)
    return written


def folder_name(run_id: str) -> str:
    """The output folder name of a run id: letters, digits, ``-``, ``_`` and ``.`` kept, anything else ``_``
    (the id itself stays as it is in every output). A run id with control characters is refused."""
    bad = control_characters(run_id)
    if bad:
        raise InputError(f"run id {run_id!r} contains the control character {bad[0]}; it cannot name a folder",
                         key="run.id")
    name = "".join(c if c.isalnum() or c in "-_." else "_" for c in run_id).strip(".")
    if not name:
        raise InputError(f"run id {run_id!r} cannot be a folder name", key="run.id")
    return name


_safe_name = folder_name


def _read_table(out_dir, name: str, missing: str, columns=()) -> pd.DataFrame:
    """One of an ingest output's tables, its ``flags`` as text ('' for none); ``missing``: the message when absent."""
    path = Path(out_dir) / name
    if not path.exists():
        raise InputError(missing, path=Path(out_dir))
    table = pd.read_csv(path, keep_default_na=True, dtype={"flags": str})
    lacking = [c for c in columns if c not in table.columns]
    if lacking:
        raise InputError(f"missing column(s) {', '.join(lacking)}", path=path)
    table["flags"] = table["flags"].fillna("")
    return table


def load_steps(out_dir) -> tuple[Scene, pd.DataFrame]:
    """Read an ingest output folder back: its :class:`Scene` (from the copied ``run.toml``) and ``steps.csv``."""
    table = _read_table(out_dir, "steps.csv", "no steps.csv (not an ingest output folder?)")
    return Scene.load(Path(out_dir) / "run.toml"), table


def load_bins(out_dir) -> pd.DataFrame:
    """An ingest output folder's ``relaxation.csv`` (the within-step flow rates of :mod:`beadflow.lab.bins`)."""
    return _read_table(out_dir, "relaxation.csv", "no relaxation.csv (an ingest output from before within-step rates "
                       "were written? ingest the run again)", BIN_COLUMNS)


__all__ = ["IngestSettings", "RunAnalysis", "analyse_run", "write_run", "ingest", "load_steps", "load_bins",
           "align_balance", "drop_duplicates", "folder_name", "COLUMNS"]

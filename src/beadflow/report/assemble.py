"""What goes into the reproducibility report, read from the stage outputs of a pipeline run.

:func:`assemble` reads the stage outputs once into a :class:`Campaign`, then calls each builder of
:data:`SECTIONS` in turn. A builder takes the campaign, returns a
:class:`~beadflow.report.build.Section` (or None to leave it out) and may add its numbers to
``campaign.data`` (what becomes ``report.json``, in SI units). A new section is one more builder in
the list (or passed to :func:`assemble` as ``sections``).
"""
from __future__ import annotations

import contextlib
import json
import re
import subprocess
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlsplit, urlunsplit

import numpy as np
import pandas as pd

from beadflow.model.options import DEFAULT_RTOL
from beadflow.model.result import STRAIN_LIMIT
from beadflow.provenance import record, strip_volatile
from beadflow.report import figures
from beadflow.report.build import Heading, Pre, Section, Text, figure_from_file, table, write_report
from beadflow.report.format import DisplayUnits, column, interval, number, percent, round_to_uncertainty, value_pm
from beadflow.report.laws import laws_section
from beadflow.report.transient import transient_section


def _json(path) -> dict:
    return json.loads(Path(path).read_text(encoding="utf-8"))


@dataclass
class Prediction:
    """One predict stage's outputs."""

    dir: Path
    summary: dict  # prediction.json
    table: pd.DataFrame  # prediction.csv
    effects: dict  # effects.json


@dataclass
class Ingest:
    """One ingest stage's outputs, and the run's own words from its run.toml."""

    dir: Path
    summary: dict  # ingest.json
    steps: pd.DataFrame  # steps.csv
    run: dict  # run.toml [run]


@dataclass
class Campaign:
    """Everything a section builder may read: the pipeline, its display units and the stage outputs."""

    pl: object
    units: DisplayUnits
    fit_out: Path
    fit: dict
    fit_effects: dict
    fit_steps: pd.DataFrame | None
    fit_curve: pd.DataFrame | None
    preds: dict  # run name -> Prediction, in stage order
    ingests: dict  # run name -> Ingest
    data: dict = field(default_factory=dict)  # report.json
    provenance: dict = field(default_factory=dict)
    #: run name -> its hold check ``(table, (t, q), model)`` (:func:`beadflow.report.transient.hold_results`
    #: keeps them here; :func:`read_campaign` puts in the fit stage's where it ran the report's model)
    _holds: dict = field(default_factory=dict)

    @property
    def settings(self) -> dict:
        return self.pl.settings

    @property
    def flexible(self) -> list:
        return [n for n, p in self.preds.items() if p.summary["kind"] == "flexible"]


def read_campaign(pl, ingest_out: dict, fit_out: Path, predicted: list) -> Campaign:
    """Read the stage outputs of campaign ``pl`` (each file once)."""
    fit_out = Path(fit_out)

    def csv(path):
        return pd.read_csv(path) if path.exists() else None

    preds = {Path(d).name: Prediction(Path(d), _json(Path(d) / "prediction.json"), pd.read_csv(Path(d) / "prediction.csv"),
                                      _json(Path(d) / "effects.json")) for d in predicted}
    ingests = {}
    for name, d in ingest_out.items():
        d = Path(d)
        run = tomllib.loads((d / "run.toml").read_text(encoding="utf-8")).get("run", {})
        ingests[name] = Ingest(d, _json(d / "ingest.json"), pd.read_csv(d / "steps.csv"), run)
    units = DisplayUnits.from_settings(pl.settings.get("report", {}), path=pl.path)
    c = Campaign(pl, units, fit_out, _json(fit_out / "fit.json"), _json(fit_out / "effects.json"),
                 csv(fit_out / "fit_steps.csv"), csv(fit_out / "fit_curve.csv"), preds, ingests)
    c.data = {"campaign": pl.settings["campaign"]["name"], "fit": _fit_numbers(c.fit), "predictions": {},
              "ingest": {}, "effects": {"fit": c.fit_effects}, "units": units.to_dict()}
    c.provenance = record(pl.root)
    c._holds.update(fit_holds(c))
    return c


def fit_holds(c: Campaign) -> dict:
    """The fit stage's hold check of every run whose report model it is (the wall and gravity the run is
    modelled with, the fitted values, the paper's closure, the same steps), with its outflow
    (``holds_flow.csv``): ``{run: (table, (t, q), model)}`` as :func:`beadflow.report.transient.hold_results`
    keeps them, so the report draws the check the fit made instead of running it again."""
    from beadflow.fit.holdcheck import HoldCheck
    from beadflow.fit.result import HOLDS_FLOW_FILE
    from beadflow.report.transient import run_model

    flow = c.fit_out / HOLDS_FLOW_FILE
    if not c.fit.get("holds") or not flow.is_file():
        return {}
    check = HoldCheck.from_dict(c.fit["holds"], pd.read_csv(flow))
    out = {}
    for name, made in check.models.items():
        if name not in c.ingests or name not in check.flows:
            continue
        model = run_model(c, name)
        same = (made.get("wall"), made.get("gravity"), made.get("law"), made.get("Phi"), made.get("E_s_Pa")) == \
            (model["wall"], model["gravity"], "mackenzie", float(c.fit["Phi"]), float(c.fit["E_s_Pa"]))
        steps = c.ingests[name].steps
        steps = steps[np.isfinite(steps["p_inlet_Pa"].to_numpy(float))]
        table = check.run_table(name)
        if same and sorted(table["step"].astype(int)) == sorted(steps["step"].astype(int)):
            out[name] = (table, check.flows[name], model)
    return out


# ------------------------------------------------------------------------------------------- sections
def summary_section(c: Campaign) -> Section:
    """The fitted parameters, and each prediction's verdicts against its data."""
    fit, u = c.fit, c.units
    sec = Section("Summary", anchor="summary")
    runs = ", ".join(r["name"] for r in fit["runs"])
    sec.add(Text(f"Fitted on {fit['n_steps']} steps of {fit['n_runs']} rigid run(s) ({runs}); the flexible runs are "
                 "predicted with no further fitting."))
    sec.add(table(_fit_rows(fit, u), left=("quantity",)))
    rows = []
    for name, p in c.preds.items():
        pj = p.summary
        v, r = pj["verdicts"], pj["residuals"]
        rows.append({"run": name, "kind": pj["kind"], "model wall": pj["wall"], "plateau in the data": v["data"]["verdict"],
                     "plateau in the model": v["model"]["verdict"],
                     "rms relative residual": percent(r["rms_rel_residual"]),
                     "largest relative residual": percent(r["max_abs_rel_residual"]),
                     "steps inside the band": f"{r['inside_band']} of {r['n_compared']}"})
        c.data["predictions"][name] = {"kind": pj["kind"], "wall": pj["wall"], "verdicts": v, "residuals": r,
                                       "validity": pj["validity"], "band": pj["band"], "table": _records(p.table)}
    sec.add(Text("Plateau verdicts (from the curve's shape) and the comparison of each prediction with its data:"))
    sec.add(table(rows, left=("run", "kind", "model wall", "plateau in the data", "plateau in the model")))
    if c.flexible:
        sec.add(_prediction_figure(c, c.flexible[0]))
    return sec


def runs_section(c: Campaign) -> Section:
    """The runs as their run.toml describes them."""
    sec = Section("Runs", anchor="runs")
    rows = []
    for name, ing in c.ingests.items():
        group = "rigid (fitted)" if name in c.settings["runs"]["rigid"] else "flexible (predicted)"
        rows.append({"run folder": name, "run id": ing.run.get("id", ""), "role": group,
                     "wall": ing.summary["run"]["wall"], "date": ing.run.get("date", ""),
                     "notes": ing.run.get("notes", "")})
    sec.add(table(rows, left=("run folder", "run id", "role", "wall", "date", "notes")))
    return sec


def prediction_section(c: Campaign) -> Section:
    """Each predicted run: its figure (the first flexible one is in the summary) and its step table."""
    u = c.units
    sec = Section("Predictions", anchor="prediction")
    if c.preds:
        sec.add(figures.parity_figure({n: (p.table, p.summary["wall"]) for n, p in c.preds.items()}, u))
    for name, p in c.preds.items():
        pj = p.summary
        sec.add(Heading(f"{name} ({pj['kind']}, {pj['wall']} wall)"))
        if not (c.flexible and name == c.flexible[0]):
            sec.add(_prediction_figure(c, name))
        sec.add(_prediction_table(p.table[p.table["point"] == "step"], u, pj["band"].get("level", 0.95)))
        for w in pj.get("warnings", []):
            sec.add(Text(in_units(w, c.units), flag="warning:"))
    return sec


def fit_section(c: Campaign) -> Section:
    """The rigid fit: figure (data, model, residuals), method and the lmfit report."""
    fit, u = c.fit, c.units
    sec = Section("Fit of the porosity and the skeleton modulus (rigid runs)", anchor="fit")
    if c.fit_steps is not None and c.fit_curve is not None:
        sec.add(figures.fit_figure(c.fit_steps, c.fit_curve, u, drawn=c.fit_out / "fit.png"))
    else:  # an older fit stage without its tables: its own figure, whose caption promises no residual panel
        sec.add(figure_from_file(c.fit_out / "fit.png", "fit", "Rigid-wall data with error bars, the fitted model, "
                                 "the Darcy line and the plateau level (the fit stage's own figure, mbar and mL/min)."))
    sc = fit["scan"]
    sec.add(Text(f"Method: {fit['method']}; {fit['nfev']} model evaluations, started from the best point of a "
                 f"{sc['shape'][0]} x {sc['shape'][1]} grid scan (porosity {number(sc['best_Phi'], 4)}, skeleton modulus "
                 f"{number(float(u.modulus(sc['best_E_s_Pa'])), 4)} {u.modulus_unit}; {sc['model']}). "
                 f"Intervals: {fit['intervals']['method']}."))
    for w in fit.get("warnings", []):
        sec.add(Text(in_units(w, c.units), flag="warning:"))
    perm = fit.get("permeability")
    if perm is not None:
        sec.add(Text(f"Permeability prefactor from the within-step relaxations (transient fit): {perm['verdict']}."))
        if (c.fit_out / "permeability.png").exists():
            sec.add(figure_from_file(c.fit_out / "permeability.png", "permeability", "Within-step flow rates (two "
                                     "standard errors, bin widths) with the time-dependent model's outflow and bin "
                                     "rates at the transient fit's values; residuals in standard errors."))
    report = c.fit_out / "fit_report.txt"
    if report.exists():
        sec.add(Pre(report.read_text(encoding="utf-8"), summary="lmfit fit report (SI units: E_s in Pa)",
                    pdf=f"lmfit's own report, in SI units, is in the HTML report and in {report.name} in the fit "
                        "folder; the values above are the same, in this report's units."))
    return sec


def validity_section(c: Campaign) -> Section:
    """Small strain, wall contact and compaction along each predicted curve."""
    sec = Section("Validity along each curve", anchor="validity")
    sec.add(Text(f"Three conditions of the model are checked along each predicted curve: small strain (the largest "
                 f"strain |eps_zz| at most {STRAIN_LIMIT:g}), contact between the bed and the sleeve wall (the bed "
                 "pushes on the wall everywhere along it) and global compaction (the porosity stays at or below "
                 "its undeformed value, phi <= Phi, as a granular bed needs)."))
    sec.add(figures.validity_figure({n: p.table for n, p in c.preds.items()}, c.units,
                                    {n: p.summary["wall"] for n, p in c.preds.items()}))
    rows = []
    for name, p in c.preds.items():
        for where, label in (("step", "measured steps"), ("grid", "dense curve")):
            v = p.summary["validity"][where]
            rows.append({"run": name, "points": label, "n": v["n"], f"strain above {STRAIN_LIMIT:g}": v["strain_above_limit"],
                         "wall contact lost": v["contact_lost"], "not compacted": v["not_compacted"],
                         "no steady state": v["no_steady_state"], "largest strain": number(v["max_strain"], 2)})
    sec.add(table(rows, left=("run", "points")))
    return sec


def regime_map_section(c: Campaign) -> Section:
    """The campaign's flexible run on the (P, S) regime map."""
    sec = Section("Where the experiment sits on the regime map", anchor="regime-map")
    wall = c.preds[c.flexible[0]].summary["wall"] if c.flexible else "membrane"
    fig, map_data = figures.regime_map_figure(c.pl, {n: i.dir for n, i in c.ingests.items()}, c.fit, c.units,
                                              resolution=c.settings["report"]["map_resolution"], wall=wall)
    sec.add(fig if fig is not None else Text(map_data.get("note", "")))
    c.data["regime_map"] = map_data
    return sec


EFFECT_WORDS = {"wall_compliance": "wall compliance", "gravity": "bed weight (gravity)", "bending": "sleeve bending",
                "coupling": "strain-porosity coupling", "transient": "transients within each hold"}


def effects_section(c: Campaign) -> Section:
    """Which optional effects each stage's model includes, and why."""
    tol = c.settings["effects"]["tolerance"]
    sec = Section("Effects ledger", anchor="effects")
    sec.add(Text(f"Every optional effect is auto, on or off per run (pipeline.toml [effects]); auto keeps an effect "
                 f"that changes the flow rate by more than {percent(tol)} at the run's pressures, judged with the full "
                 "model at probe pressures (with a safety factor of 2)."))
    ledgers = [("fit", led) for led in c.fit_effects["ledgers"]]
    for name, p in c.preds.items():
        c.data["effects"][name] = p.effects
        ledgers += [(f"predict {name}", led) for led in p.effects["ledgers"]]
    rows = []
    for stage, led in ledgers:
        for e in led["effects"]:
            if e["effect"] == "transient":
                e = transient_row(c, stage, led["run"], e)
            rows.append({"stage": stage, "run": led["run"], "effect": EFFECT_WORDS.get(e["effect"], e["effect"]),
                         "setting": f"{e['effect']} = {e['setting']}", "used": bool(e["used"]),
                         "change of the flow rate": percent(e["influence"]) if e["influence"] is not None else "n/a",
                         "why": e["reason"]})
    sec.add(table(rows, left=("stage", "run", "effect", "setting", "why")))
    sec.add(Text("The model each stage ran with:"))
    models = [{"stage": "fit", "run": ", ".join(led["run"] for led in c.fit_effects["ledgers"]), **c.fit_effects["model"]}]
    models += [{"stage": "predict", "run": name, **p.effects["ledgers"][0]["solve_options"]} for name, p in c.preds.items()]
    keys = list(dict.fromkeys(k for m in models for k in m))
    sec.add(table([{("wall model" if k == "wall" else k): _word(m.get(k, "")) for k in keys} for m in models],
                  left=("stage", "run", "wall model")))
    return sec


def ingest_section(c: Campaign) -> Section:
    """Each run's QC figure and step table."""
    u = c.units
    sec = Section("Ingest quality control", anchor="ingest")
    default_units = (u.flow_unit, u.pressure_unit) == ("mL/min", "mbar")
    for name, ing in c.ingests.items():
        ij, steps = ing.summary, ing.steps
        sec.add(Heading(f"{name} ({ij['run']['wall']})"))
        qc = ing.dir / "qc.png"
        if qc.exists() and default_units:
            sec.add(figure_from_file(qc, f"qc-{name}", f"{name}: collected mass, and the controller, target and inlet "
                                     "pressures, against time, with the window used for each step (green: steady, red: "
                                     "not steady); below, each step's flow rate against its inlet pressure."))
        elif qc.exists():
            sec.add(Text(f"The ingest QC figure of {name} ({qc.name} in its ingest folder) is drawn in the lab's "
                         "default units, not in this report's, and is left out here."))
        sec.add(_ingest_table(steps, u))
        lines = ij["inputs"]["balance"]["lines"]
        sec.add(Text("Balance lines: " + ", ".join(f"{k} {v}" for k, v in lines.items())
                     + f"; beaker emptyings stitched: {len(ij.get('emptyings', []))}."))
        for w in ij.get("warnings", []):
            sec.add(Text(in_units(w, c.units), flag="warning:"))
        c.data["ingest"][name] = {"steps": _records(steps), "balance_lines": lines,
                                  "raw_sha256": {k: v["sha256"] for k, v in ij["inputs"].items()}}
    return sec


def solver_section(c: Campaign) -> Section:
    """Accuracy and time of the solver at these settings, on the predicted runs' best-fit curves."""
    sec = Section("Solver accuracy and time for these settings", anchor="solver")
    solver = solver_check(c)
    c.data["solver"] = strip_volatile(solver)
    sec.add(Text(f"The predicted curves were solved with the kirchhoff method at a requested relative accuracy of "
                 f"{number(c.settings['solver']['rtol'], 2)} ([solver] rtol). Re-solving the best-fit curve of each "
                 f"predicted run: largest estimated relative error {number(solver['max_estimated_rel_error'], 2)}, "
                 f"{number(solver['elapsed_s']['per_point_ms'], 3)} ms a point ({solver['n_points']} points, one solve "
                 f"each). The paper's finite-difference scheme (newton-fd, its own tolerance "
                 f"{number(NEWTON_FD_TOL, 2)}) re-solves {solver['n_points_newton_fd']} of them, where either method "
                 "works hardest (each curve's lowest, middle and highest pressure, and the point of largest estimated "
                 "error at each resolution the kirchhoff solve used): largest difference "
                 f"{number(solver['max_diff_newton_fd'], 2)}."))
    worst = solver.get("worst_newton_fd")
    if worst and worst["difference"] > DISAGREEMENT:
        sec.add(Text(f"the two methods disagree: {worst['run']} at {number(float(c.units.pressure(worst['p_inlet_Pa'])), 4)} "
                     f"{c.units.pressure_unit} differs by {number(worst['difference'], 2)}, more than "
                     f"{number(DISAGREEMENT, 2)} (ten times newton-fd's tolerance); the prediction's flow rates may be "
                     "wrong there.", flag="warning:"))
    return sec


def provenance_section(c: Campaign) -> Section:
    """Code, machine, inputs and seeds."""
    s, rec = c.settings, c.provenance
    raw = {f"{name}/{v['file']}": v["sha256"] for name, ing in c.ingests.items() for v in ing.summary["inputs"].values()}
    seeds = {"fit.seed (posterior)": s["fit"]["seed"], "predict.seed (band)": s["predict"]["seed"]}
    git = rec.get("git") or {}
    sec = Section("Provenance", anchor="provenance")
    sec.add(table([{"item": "git commit", "value": git.get("commit", "not a git work tree")},
                   {"item": "uncommitted changes", "value": _dirty_words(git.get("dirty"))},
                   {"item": "report built (UTC)", "value": rec["when"]},
                   {"item": "pipeline.toml sha256", "value": c.pl.sha256},
                   {"item": "platform", "value": rec["machine"]["platform"]}], left=("item", "value")))
    sec.add(Heading("Versions"))
    sec.add(table([{"package": k, "version": v} for k, v in rec["versions"].items()], left=("package", "version")))
    sec.add(Heading("Raw files (sha256)"))
    sec.add(table([{"file": k, "sha256": v} for k, v in raw.items()], left=("file", "sha256")))
    sec.add(Heading("Seeds"))
    sec.add(table([{"seed": k, "value": str(v)} for k, v in seeds.items()], left=("seed",)))
    sec.add(Heading("pipeline.toml as used"))
    sec.add(Pre(c.pl.text.decode("utf-8")))
    c.data["provenance"] = {"versions": rec["versions"], "machine": rec["machine"], "git": git, "when": rec["when"],
                            "pipeline_sha256": c.pl.sha256, "raw_sha256": raw, "seeds": seeds}
    return sec


def reproduce_section(c: Campaign) -> Section:
    """The commands that rebuild this report from the raw files."""
    git = c.provenance.get("git") or {}
    sec = Section("How to reproduce", anchor="reproduce")
    sec.add(Pre(reproduce_commands(c.pl, git)))
    sec.add(Text("Identical reruns give identical numbers in every table: report.json holds them all, in SI units "
                 "(m^3/s, Pa). Only these entries differ between reruns: timestamps (when, created_utc), timings "
                 "(elapsed_s, seconds) and the git state (git) if the work tree changed; they are listed in "
                 "report.json under volatile_keys."))
    if git.get("dirty"):
        sec.add(Text("this report was built from a work tree with uncommitted changes.", flag="Note:"))
    return sec


#: The report's sections, in order: each takes the :class:`Campaign` and returns a Section or None.
SECTIONS = [summary_section, runs_section, prediction_section, fit_section, laws_section, validity_section,
            regime_map_section,
            effects_section, ingest_section, transient_section, solver_section, provenance_section, reproduce_section]
#: Groups of builders :func:`assemble` hands each to a forked child (:mod:`beadflow.forked`: a second core's worth)
#: while it builds the others: the regime map, and the sleeve's hold check (the effects ledger's and the
#: transient section's) with the solver check. They read only the stage outputs and write their own keys of
#: ``report.json``; the report is the same either way (tests/report/test_report.py builds it both ways).
LATER = ((regime_map_section,), (effects_section, transient_section, solver_section))


def _build(c: Campaign, builders) -> list:
    """``(section, what it added to or changed in campaign.data)`` of each builder in turn, on ``c``."""
    import pickle

    out = []
    for b in builders:
        before = {k: pickle.dumps(v) for k, v in c.data.items()}
        sec = b(c)
        out.append((sec, {k: v for k, v in c.data.items() if before.get(k) != pickle.dumps(v)}))
    return out


def assemble(pl, ingest_out: dict, fit_out: Path, predicted: list, out: Path, *, sections=None,
             progress=None) -> dict:
    """Build the report of campaign ``pl`` into ``out`` (report.html, report.json, report.pdf).

    ``sections`` (default :data:`SECTIONS`) are the builders called in order; returns the written paths.
    ``progress(done, total, what)``, if given, is called after each section and after the files are written.
    """
    from beadflow import forked

    builders = SECTIONS if sections is None else sections
    total = len(builders) + 1
    tick = progress or (lambda done, total, what=None: None)
    c = read_campaign(pl, ingest_out, fit_out, predicted)
    groups = [[b for b in builders if b in group] for group in LATER]
    pending = {}
    done = {}
    built = []
    with contextlib.ExitStack() as children:  # leaving on an error: no child computes on for a result nobody reads
        for g in groups:
            if g:
                result = children.enter_context(forked.running(_build, c, g))
                pending.update((b, (g, result)) for b in g)
        for k, b in enumerate(builders):
            if b in pending:
                group, result = pending[b]
                if b not in done:
                    done.update(zip(group, result()))
                sec, data = done[b]
                c.data.update(data)
                built.append(sec)
            else:
                built.append(b(c))
            tick(k + 1, total, getattr(b, "__name__", "section").removesuffix("_section").replace("_", " "))
    s, rec = pl.settings, c.provenance
    title = s["report"]["title"] or f"beadflow report: {s['campaign']['name']}"
    subtitle = f"campaign {s['campaign']['name']} · beadflow {rec['versions']['beadflow']} · {rec['when']}"
    paths = write_report(out, title, [b for b in built if b is not None], c.data, pdf=s["report"]["pdf"],
                         subtitle=subtitle)
    tick(total, total, "HTML, JSON and PDF written")
    return paths


# ------------------------------------------------------------------------------------------- parts
def _fit_rows(fit, u: DisplayUnits) -> list:
    m = float(u.modulus(1.0))
    rows = [{"quantity": "porosity Phi", "value": value_pm(fit["Phi"], fit["Phi_stderr"]),
             "95% interval": _interval(fit, "Phi", 1.0)},
            {"quantity": f"skeleton modulus E_s ({u.modulus_unit})",
             "value": value_pm(fit["E_s_Pa"] * m, fit["E_s_Pa_stderr"] * m), "95% interval": _interval(fit, "E_s_Pa", m)},
            {"quantity": "correlation of Phi and E_s", "value": number(fit["correlation"], 3), "95% interval": ""},
            {"quantity": "chi-square / degrees of freedom", "value": f"{number(fit['chi_square'], 4)} / {fit['dof']}",
             "95% interval": ""}]
    if "chi_square_p_value" in fit:
        rows.append({"quantity": "p-value of the chi-square", "value": number(fit["chi_square_p_value"], 2),
                     "95% interval": ""})
    return rows


def _interval(fit, name, scale) -> str:
    iv = fit.get("intervals", {}).get(name, {}).get("2sigma")
    err = fit.get(f"{name}_stderr")
    if not iv or err is None:
        return "n/a"
    return interval(iv[0] * scale, iv[1] * scale, err * scale)


def _prediction_figure(c: Campaign, name):
    p = c.preds[name]
    return figures.prediction_figure(name, p.table, p.summary, c.units, c.fit_steps, c.fit_curve,
                                     drawn=p.dir / "prediction.png")


def _prediction_table(steps, u: DisplayUnits, level):
    rows = []
    pressures = column(u.pressure(steps["p_inlet_Pa"].to_numpy(float)))
    for r, p_text in zip(steps.itertuples(), pressures):
        lo, hi, q = (float(u.flow(getattr(r, k))) for k in ("q_lo_m3_per_s", "q_hi_m3_per_s", "q_pred_m3_per_s"))
        sd = (hi - lo) / 4 if np.isfinite(hi - lo) and hi > lo else abs(q) * 1e-4
        qv, _, k = round_to_uncertainty(q, sd)
        rows.append({"step": _int(r.step), f"inlet pressure ({u.pressure_unit})": p_text,
                     f"measured flow ({u.flow_unit})": value_pm(float(u.flow(r.q_meas_m3_per_s)),
                                                                float(u.flow(r.q_meas_stderr_m3_per_s))),
                     f"predicted flow ({u.flow_unit})": qv if k == 0 else number(q, 5),
                     f"{level:.0%} band ({u.flow_unit})": interval(lo, hi, sd),
                     "residual (standard errors)": number(r.residual_sigma, 2),
                     "largest strain": number(r.max_strain, 2), "regime": r.regime})
    return table(rows, left=("regime",))


def _ingest_table(steps, u: DisplayUnits):
    rows = []
    p_set = column(u.pressure(steps["p_set_Pa"].to_numpy(float)))
    head = column(u.pressure(steps["p_hydrostatic_Pa"].to_numpy(float)))
    for r, set_text, head_text in zip(steps.itertuples(), p_set, head):
        row = {"step": _int(r.step), f"set pressure ({u.pressure_unit})": set_text}
        if hasattr(r, "p_inlet_std_Pa"):
            row[f"inlet pressure ({u.pressure_unit}, ± s.d.)"] = value_pm(float(u.pressure(r.p_inlet_Pa)),
                                                                           float(u.pressure(r.p_inlet_std_Pa)))
        else:
            row[f"inlet pressure ({u.pressure_unit})"] = number(float(u.pressure(r.p_inlet_Pa)))
        row[f"reservoir head ({u.pressure_unit})"] = head_text
        row[f"flow ({u.flow_unit}, ± s.e.)"] = value_pm(float(u.flow(r.q_m3_per_s)), float(u.flow(r.q_stderr_m3_per_s)))
        row["samples"] = _int(r.n_samples)
        row["steady"] = bool(r.steady)
        row["flags"] = "" if pd.isna(r.flags) else str(r.flags)
        rows.append(row)
    return table(rows, left=("flags",), marked=("steady",))


_SI_QUANTITY = re.compile(r"(?<![\w.])(-?\d+(?:\.\d+)?(?:e[+-]?\d+)?) (Pa|m\^3/s)\b")


def in_units(text: str, u: DisplayUnits) -> str:
    """``text`` (a stage's warning) with every ``<number> Pa`` or ``<number> m^3/s`` in the display units."""
    def convert(m):
        x = float(m.group(1))
        if m.group(2) == "Pa":
            return f"{number(float(u.pressure(x)), 4)} {u.pressure_unit}"
        return f"{number(float(u.flow(x)), 4)} {u.flow_unit}"
    return _SI_QUANTITY.sub(convert, str(text))


def transient_row(c: Campaign, stage: str, run: str, e: dict) -> dict:
    """The ledger's ``transient`` row as it ran: the fit's own decision from its hold check (``fit.json``
    ``holds``), and for a prediction the steady model with the report's hold check of that run."""
    if stage == "fit":
        holds = (c.fit.get("holds") or {}).get("effect")
        return {**e, **{k: holds[k] for k in ("setting", "used", "influence", "reason") if k in holds}} if holds else e
    from beadflow.report.transient import hold_results

    held = hold_results(c, run)
    if isinstance(held, str):
        return {**e, "used": False, "influence": None, "reason": f"predicted with the steady model; no hold check ({held})"}
    worst = float(np.max(np.abs(held[0]["window_bias"])))
    return {**e, "used": False, "influence": worst,
            "reason": f"predicted with the steady model; the hold check ({held[2]['wall']} wall, section Transients "
                      f"within each hold) finds every window-mean flow within {percent(max(worst, 1e-5))} of the steady "
                      "flow"}


def _dirty_words(dirty) -> str:
    if dirty is None:
        return "n/a"
    return "yes: this report was built from a work tree with uncommitted changes" if dirty else "none"


def _int(x) -> str:
    return "" if pd.isna(x) else str(int(x))


def _word(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    return str(v)


def _fit_numbers(fit) -> dict:
    keys = ("Phi", "Phi_stderr", "E_s_Pa", "E_s_Pa_stderr", "correlation", "chi_square", "reduced_chi_square", "dof",
            "n_steps", "n_runs", "intervals", "warnings", "settings")
    return {k: fit[k] for k in keys if k in fit}


def _records(df) -> list:
    return json.loads(df.to_json(orient="records", double_precision=15))


def _public_url(url: str) -> str:
    """A remote URL without any user name or token in it."""
    try:
        parts = urlsplit(url)
    except ValueError:
        return url
    if parts.scheme and "@" in parts.netloc:
        return urlunsplit(parts._replace(netloc=parts.netloc.rsplit("@", 1)[1]))
    return url


def git_remote(root) -> str | None:
    """``git remote get-url origin`` in ``root`` (credentials removed), or None without git or a remote."""
    try:
        r = subprocess.run(["git", "-C", str(root), "remote", "get-url", "origin"], capture_output=True, text=True, check=False,
                           timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    url = r.stdout.strip()
    return _public_url(url) if r.returncode == 0 and url else None


def _git_toplevel(root) -> Path | None:
    try:
        r = subprocess.run(["git", "-C", str(root), "rev-parse", "--show-toplevel"], capture_output=True, text=True, check=False,
                           timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return Path(r.stdout.strip()) if r.returncode == 0 and r.stdout.strip() else None


def reproduce_commands(pl, git: dict) -> str:
    """Shell commands that rebuild the report: clone the real remote (or go to the project) at the commit."""
    commit = git.get("commit")
    top = _git_toplevel(pl.root) if commit else None
    remote = git_remote(pl.root) if commit else None
    toml = pl.path.name
    if top is not None:
        try:
            toml = str(pl.path.relative_to(top.resolve()))
        except ValueError:
            pass
    lines = []
    if remote:
        lines.append(f"git clone {remote} beadflow && cd beadflow && git checkout {commit}")
    elif commit:
        lines.append(f"cd {top or pl.root} && git checkout {commit}    # no git remote: the project's own folder")
    else:
        lines.append(f"cd {pl.root}    # not a git work tree: no commit to check out")
    lines += ["python3 -m venv .venv && . .venv/bin/activate && pip install -e .",
              f"beadflow run {toml} --force        # every stage, from the raw files",
              f"beadflow status {toml}             # what is stale and why"]
    return "\n".join(lines)


#: newton-fd's own tolerance in the solver check (its default grid tolerance on the L1 change of phi, 1e-4):
#: the difference it leaves from an exact answer is its discretisation error, up to about that in Q.
NEWTON_FD_TOL = DEFAULT_RTOL["newton-fd"]
#: The solver check calls the two methods in disagreement where their flow rates differ by more than this
#: (ten times newton-fd's own tolerance).
DISAGREEMENT = 10 * NEWTON_FD_TOL


def check_points(P, est, nodes) -> np.ndarray:
    """The points of a curve the solver check re-solves with newton-fd (sorted indices): the lowest, middle
    and highest pressure, and at each resolution the Kirchhoff solve used (``nodes``) its point of largest
    estimated error ``est``, the hardest for that method.

    A disagreement of the two methods comes from one of them going wrong where it works hardest (newton-fd:
    the steepest profile, at the highest pressure; Kirchhoff: the largest error estimate at a resolution,
    just before it needs the next one) or from a difference in the model they solve, which shows at every
    pressure; the points in between lie on the same smooth curve of both."""
    P, est, nodes = (np.asarray(x, dtype=float).ravel() for x in (P, est, nodes))
    order = np.argsort(P, kind="stable")
    pick = {int(order[0]), int(order[P.size // 2]), int(order[-1])}
    for level in np.unique(nodes[np.isfinite(nodes)]):
        at = np.flatnonzero((nodes == level) & np.isfinite(est))
        if at.size:
            pick.add(int(at[np.argmax(est[at])]))
    return np.array(sorted(pick), dtype=int)


def solver_check(c: Campaign) -> dict:
    """Re-solve each predicted run's best-fit curve: error estimates and time (every step), and the
    difference from newton-fd, the paper's scheme, at the steps :func:`check_points` picks."""
    from beadflow.lab.scene import Scene
    from beadflow.model.solve import solve

    fit, rtol = c.fit, c.settings["solver"]["rtol"]
    errs, n, n_fd, times, worst = [], 0, 0, [], None
    for name, p in c.preds.items():
        scene = Scene.load(Path(p.summary["run"]["folder"]) / "run.toml")
        pr = p.table.loc[p.table["point"] == "step", "p_inlet_Pa"].to_numpy(float)
        opts = p.effects["ledgers"][0]["solve_options"]
        kw = scene.model_inputs(fit["E_s_Pa"], pr)
        kw.update(Phi=fit["Phi"], profiles=False, errors="flag", wall=opts["wall"], gravity=opts["gravity"])
        if opts["wall"] != "rigid":
            kw["bending"] = opts.get("bending", "on")
        else:
            kw.pop("S", None), kw.pop("T", None)
        t0 = time.perf_counter()
        r = solve(rtol=rtol, **kw)
        times.append(time.perf_counter() - t0)
        ok = np.asarray(r.status) == "ok"
        est = np.asarray(r.estimated_rel_error, dtype=float)
        errs.append(float(np.nanmax(est[ok])) if ok.any() else float("nan"))
        if kw.get("bending", "on") == "on" and ok.any():
            at = np.flatnonzero(ok)[check_points(pr[ok], est[ok], np.asarray(r.nodes, dtype=float)[ok])]
            sub = {k: (np.asarray(v)[at] if np.ndim(v) else v) for k, v in kw.items()}
            fd = solve(method="newton-fd", rtol=NEWTON_FD_TOL, **sub)
            both = np.asarray(fd.status) == "ok"
            n_fd += int(at.size)
            if both.any():
                d = np.abs(np.asarray(fd.Q, dtype=float)[both] / np.asarray(r.Q, dtype=float)[at][both] - 1)
                k = int(np.argmax(d))
                if worst is None or d[k] > worst["difference"]:
                    worst = {"run": name, "p_inlet_Pa": float(pr[at][both][k]), "difference": float(d[k])}
        n += int(np.size(pr))
    total = float(np.sum(times))
    return {"rtol": rtol, "max_estimated_rel_error": float(np.nanmax(errs)),
            "max_diff_newton_fd": worst["difference"] if worst else float("nan"), "n_points": n,
            "n_points_newton_fd": n_fd, "worst_newton_fd": worst,
            "elapsed_s": {"total": total, "per_point_ms": 1e3 * total / max(n, 1)}}

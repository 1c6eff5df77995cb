"""What goes into the reproducibility report, read from the stage outputs of a pipeline run."""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from beadflow import provenance
from beadflow.report import figures
from beadflow.report.build import Section, esc, figure_from_file, table_html, write_report


def _json(path) -> dict:
    return json.loads(Path(path).read_text(encoding="utf-8"))


def _pre(text) -> str:
    return f"<pre>{esc(text)}</pre>"


def _p(text) -> str:
    return f"<p>{text}</p>"


def _fmt_pm(v, e, digits=4) -> str:
    return f"{v:.{digits}g} &plusmn; {e:.2g}"


def assemble(pl, ingest_out: dict, fit_out: Path, predicted: list, out: Path) -> dict:
    """Build the report of campaign ``pl`` into ``out`` (report.html, report.json, report.pdf)."""
    s = pl.settings
    fit = _json(fit_out / "fit.json")
    fit_effects = _json(fit_out / "effects.json")
    preds = {d.name: (_json(d / "prediction.json"), pd.read_csv(d / "prediction.csv"), _json(d / "effects.json"))
             for d in predicted}
    ingests = {name: (_json(d / "ingest.json"), pd.read_csv(d / "steps.csv")) for name, d in ingest_out.items()}
    data = {"campaign": s["campaign"]["name"], "fit": _fit_numbers(fit), "predictions": {}, "ingest": {},
            "effects": {"fit": fit_effects}}
    sections = []

    # --------------------------------------------------------------------------------------- summary
    summ = Section("Summary", anchor="summary")
    rows = [{"quantity": "porosity Phi", "value": _fmt_pm(fit["Phi"], fit["Phi_stderr"]),
             "95% interval": _interval(fit, "Phi")},
            {"quantity": "skeleton modulus E_s (Pa)", "value": _fmt_pm(fit["E_s_Pa"], fit["E_s_Pa_stderr"]),
             "95% interval": _interval(fit, "E_s_Pa")},
            {"quantity": "correlation(Phi, E_s)", "value": f"{fit['correlation']:.3f}", "95% interval": ""},
            {"quantity": "chi-square / dof", "value": f"{fit['chi_square']:.4g} / {fit['dof']}", "95% interval": ""}]
    summ.add(_p(f"Fitted on {fit['n_steps']} steps of {fit['n_runs']} rigid run(s) "
                f"({', '.join(r['name'] for r in fit['runs'])}); the flexible runs are predicted with no further fitting."))
    summ.add(table_html(rows, left=("quantity", "value", "95% interval"),
                        fmt={"value": lambda v: v, "95% interval": lambda v: v}))
    vrows = []
    for name, (pj, table, _eff) in preds.items():
        v = pj["verdicts"]
        r = pj["residuals"]
        vrows.append({"run": name, "kind": pj["kind"], "model wall": pj["wall"], "data": v["data"]["verdict"],
                      "model": v["model"]["verdict"], "rms rel. residual": r["rms_rel_residual"],
                      "steps inside band": f"{r['inside_band']} of {r['n_compared']}"})
        data["predictions"][name] = {"kind": pj["kind"], "wall": pj["wall"], "verdicts": v, "residuals": r,
                                     "validity": pj["validity"], "band": pj["band"],
                                     "table": _records(table)}
    summ.add(_p("Plateau verdicts (from the curve's shape) and the comparison of each prediction with its data:"))
    summ.add(table_html(vrows, left=("run", "kind", "model wall", "data", "model")))
    flex = [n for n, (pj, _, _) in preds.items() if pj["kind"] == "flexible"]
    if flex:
        summ.add(figure_from_file(Path([d for d in predicted if d.name == flex[0]][0]) / "prediction.png",
                                  f"prediction-{flex[0]}", f"Flexible-sleeve prediction for {flex[0]} from the rigid fit, "
                                  "with its band, against the data."))
    sections.append(summ)

    # --------------------------------------------------------------------------------------- prediction
    sec = Section("Flexible prediction", anchor="prediction")
    for d in predicted:
        pj, table, _eff = preds[d.name]
        sec.add(f"<h3>{esc(d.name)} ({esc(pj['kind'])}, {esc(pj['wall'])} wall)</h3>")
        if not (flex and d.name == flex[0]):
            sec.add(figure_from_file(d / "prediction.png", f"prediction-{d.name}",
                                     f"Prediction for {d.name} ({pj['kind']}), band from {pj['band']['n_samples']} "
                                     f"samples of the fitted parameters."))
        steps = table[table["point"] == "step"]
        cols = [c for c in ("step", "p_inlet_Pa", "q_meas_m3_per_s", "q_pred_m3_per_s", "q_lo_m3_per_s",
                            "q_hi_m3_per_s", "residual_sigma", "max_strain", "regime") if c in steps]
        sec.add(table_html(steps[cols], left=("regime",)))
        for w in pj.get("warnings", []):
            sec.add(_p(f"<span class='flag'>warning:</span> {esc(w)}"))
    sections.append(sec)

    # --------------------------------------------------------------------------------------- fit
    sec = Section("Fit of Phi and E_s (rigid runs)", anchor="fit")
    sec.add(figure_from_file(fit_out / "fit.png", "fit", "Rigid-wall data with error bars, the fitted model and "
                             "its residuals; the Darcy line and the plateau level for reference."))
    sec.add(_p(f"Method: {esc(fit['method'])}; {fit['nfev']} model evaluations; scan start "
               f"Phi = {fit['scan']['best_Phi']:.4g}, E_s = {fit['scan']['best_E_s_Pa']:.4g} Pa "
               f"({esc(fit['scan']['model'])}). Intervals: {esc(fit['intervals']['method'])}."))
    for w in fit.get("warnings", []):
        sec.add(_p(f"<span class='flag'>warning:</span> {esc(w)}"))
    sec.add("<details><summary>lmfit fit report</summary>" + _pre((fit_out / "fit_report.txt").read_text()) + "</details>")
    sections.append(sec)

    # --------------------------------------------------------------------------------------- validity
    sec = Section("Validity along each curve", anchor="validity")
    sec.add(_p("Small strain (max |eps_zz| <= 0.2), wall contact (eq. contcondnond) and global compaction "
               "(phi <= Phi, needed for granular beds) along each predicted curve."))
    sec.add(figures.validity_figure({n: t for n, (_, t, _) in preds.items()}))
    vrows = []
    for name, (pj, _, _) in preds.items():
        for where in ("step", "grid"):
            v = pj["validity"][where]
            vrows.append({"run": name, "points": where, "n": v["n"], "strain > 0.2": v["strain_above_limit"],
                          "contact lost": v["contact_lost"], "not compacted": v["not_compacted"],
                          "no steady state": v["no_steady_state"], "max strain": v["max_strain"]})
    sec.add(table_html(vrows, left=("run", "points")))
    sections.append(sec)

    # --------------------------------------------------------------------------------------- regime map
    sec = Section("Where the experiment sits on the regime map", anchor="regime-map")
    fig, map_data = figures.regime_map_figure(pl, ingest_out, fit, resolution=s["report"]["map_resolution"])
    sec.add(fig if fig is not None else _p(esc(map_data.get("note", ""))))
    data["regime_map"] = map_data
    sections.append(sec)

    # --------------------------------------------------------------------------------------- effects
    sec = Section("Effects ledger", anchor="effects")
    sec.add(_p(f"Every optional effect is auto, on or off per scene (pipeline.toml [effects]); auto keeps an effect "
               f"that changes Q by more than {s['effects']['tolerance']:g} (relative) at the scene's pressures, judged "
               "with the full model at probe pressures (with a safety factor of 2)."))
    ledgers = [("fit", led) for led in fit_effects["ledgers"]]
    for name, (_, _, eff) in preds.items():
        data["effects"][name] = eff
        ledgers += [(f"predict {name}", led) for led in eff["ledgers"]]
    rows = []
    for stage, led in ledgers:
        for e in led["effects"]:
            rows.append({"stage": stage, "run": led["run"], "effect": e["effect"], "setting": e["setting"],
                         "used": e["used"], "influence on Q": e["influence"] if e["influence"] is not None else "n/a",
                         "why": e["reason"]})
    sec.add(table_html(rows, left=("stage", "run", "effect", "setting", "why")))
    sec.add(_p("Models run: fit " + esc(json.dumps(fit_effects["model"])) + "; " + "; ".join(
        f"{esc(n)} {esc(json.dumps(e['ledgers'][0]['solve_options']))}" for n, (_, _, e) in preds.items())))
    sections.append(sec)

    # --------------------------------------------------------------------------------------- ingest QC
    sec = Section("Ingest quality control", anchor="ingest")
    for name, (ij, steps) in ingests.items():
        sec.add(f"<h3>{esc(name)} ({esc(ij['run']['wall'])})</h3>")
        qc = ingest_out[name] / "qc.png"
        if qc.exists():
            sec.add(figure_from_file(qc, f"qc-{name}", f"{name}: raw mass and pressure against time, with the "
                                                       "windows used for each step."))
        cols = [c for c in ("step", "p_set_Pa", "p_inlet_Pa", "p_hydrostatic_Pa", "q_m3_per_s", "q_stderr_m3_per_s",
                            "n_samples", "steady", "flags") if c in steps]
        sec.add(table_html(steps[cols].fillna(""), left=("flags",)))
        lines = ij["inputs"]["balance"]["lines"]
        sec.add(_p("Balance lines: " + ", ".join(f"{esc(k)} {v}" for k, v in lines.items())
                   + f"; beaker emptyings stitched: {len(ij.get('emptyings', []))}."))
        data["ingest"][name] = {"steps": _records(steps), "balance_lines": lines,
                                "raw_sha256": {k: v["sha256"] for k, v in ij["inputs"].items()}}
    sections.append(sec)

    # --------------------------------------------------------------------------------------- solver
    sec = Section("Solver accuracy and time for these settings", anchor="solver")
    solver = _solver_check(pl, preds, fit)
    data["solver"] = provenance.strip_volatile(solver)
    sec.add(_p(f"Every flow rate was solved with the kirchhoff method at rtol = {s['solver']['rtol']:g}. Re-solving "
               f"the best-fit curve of each predicted run: largest estimated relative error "
               f"{solver['max_estimated_rel_error']:.2g}, largest difference from the paper's finite-difference "
               f"scheme (newton-fd, its own tolerance 1e-4) {solver['max_diff_newton_fd']:.2g}; "
               f"{solver['elapsed_s']['per_point_ms']:.3g} ms a point ({solver['n_points']} points, median of 3)."))
    sections.append(sec)

    # --------------------------------------------------------------------------------------- provenance
    rec = provenance.record(pl.root)
    raw = {}
    for name, (ij, _) in ingests.items():
        for k, v in ij["inputs"].items():
            raw[f"{name}/{v['file']}"] = v["sha256"]
    seeds = {"fit.seed (posterior)": s["fit"]["seed"], "predict.seed (band)": s["predict"]["seed"]}
    sec = Section("Provenance", anchor="provenance")
    git = rec.get("git") or {}
    sec.add(table_html([{"item": "git commit", "value": git.get("commit", "not a git work tree")},
                        {"item": "uncommitted changes", "value": str(git.get("dirty", "n/a"))},
                        {"item": "report built (UTC)", "value": rec["when"]},
                        {"item": "pipeline.toml sha256", "value": pl.sha256},
                        {"item": "platform", "value": rec["machine"]["platform"]}], left=("item", "value")))
    sec.add("<h3>Versions</h3>" + table_html([{"package": k, "version": v} for k, v in rec["versions"].items()],
                                              left=("package", "version")))
    sec.add("<h3>Raw files (sha256)</h3>" + table_html([{"file": k, "sha256": v} for k, v in raw.items()],
                                                        left=("file", "sha256")))
    sec.add("<h3>Seeds</h3>" + table_html([{"seed": k, "value": v} for k, v in seeds.items()], left=("seed",)))
    sec.add("<h3>pipeline.toml as used</h3>" + _pre(pl.text.decode("utf-8")))
    sections.append(sec)
    data["provenance"] = {"versions": rec["versions"], "machine": rec["machine"], "git": git, "when": rec["when"],
                          "pipeline_sha256": pl.sha256, "raw_sha256": raw, "seeds": seeds}

    # --------------------------------------------------------------------------------------- reproduce
    sec = Section("How to reproduce", anchor="reproduce")
    commit = git.get("commit", "<commit>")
    cmds = (f"git clone <this repository> beadflow && cd beadflow && git checkout {commit}\n"
            "python3 -m venv .venv && . .venv/bin/activate && pip install -e .\n"
            f"beadflow run {pl.path.name} --force        # every stage, from the raw files\n"
            f"beadflow status {pl.path.name}             # what is stale and why")
    sec.add(_pre(cmds))
    sec.add(_p("Identical reruns give identical numbers in every table: <code>report.json</code> holds them all. "
               "Only these entries differ between reruns: timestamps (<code>when</code>, <code>created_utc</code>), "
               "timings (<code>elapsed_s</code>, <code>seconds</code>) and the git state (<code>git</code>) if the work "
               "tree changed; they are listed in <code>report.json</code> under <code>volatile_keys</code>."
               + (" <span class='flag'>This report was built from a work tree with uncommitted changes.</span>"
                  if git.get("dirty") else "")))
    sections.append(sec)

    title = s["report"]["title"] or f"beadflow report: {s['campaign']['name']}"
    subtitle = (f"campaign <code>{esc(s['campaign']['name'])}</code> &middot; beadflow {esc(rec['versions']['beadflow'])}"
                f" &middot; {esc(rec['when'])}")
    return write_report(out, title, sections, data, pdf=s["report"]["pdf"], subtitle=subtitle)


def _interval(fit, name) -> str:
    iv = fit.get("intervals", {}).get(name, {}).get("2sigma")
    return f"[{iv[0]:.5g}, {iv[1]:.5g}]" if iv else "n/a"


def _fit_numbers(fit) -> dict:
    keys = ("Phi", "Phi_stderr", "E_s_Pa", "E_s_Pa_stderr", "correlation", "chi_square", "reduced_chi_square", "dof",
            "n_steps", "n_runs", "intervals", "warnings", "settings")
    return {k: fit[k] for k in keys if k in fit}


def _records(df) -> list:
    return json.loads(df.to_json(orient="records", double_precision=15))


def _solver_check(pl, preds, fit) -> dict:
    """Re-solve each predicted run's best-fit curve: error estimates, newton-fd difference, time."""
    from beadflow.model.solve import solve
    from beadflow.lab.scene import Scene

    errs, diffs, n, times = [], [], 0, []
    for name, (pj, table, eff) in preds.items():
        run_toml = Path(pj["run"]["folder"]) / "run.toml"
        scene = Scene.load(run_toml)
        p = table.loc[table["point"] == "step", "p_inlet_Pa"].to_numpy(float)
        opts = eff["ledgers"][0]["solve_options"]
        kw = scene.model_inputs(fit["E_s_Pa"], p)
        kw.update(Phi=fit["Phi"], profiles=False, errors="flag", wall=opts["wall"], gravity=opts["gravity"])
        if opts["wall"] != "rigid":
            kw["bending"] = opts.get("bending", "on")
        else:
            kw.pop("S", None), kw.pop("T", None)
        ts = []
        for _ in range(3):
            t0 = time.perf_counter()
            r = solve(rtol=pl.settings["solver"]["rtol"], **kw)
            ts.append(time.perf_counter() - t0)
        times.append(float(np.median(ts)))
        ok = np.asarray(r.status) == "ok"
        errs.append(float(np.nanmax(np.asarray(r.estimated_rel_error)[ok])) if ok.any() else float("nan"))
        if kw.get("bending", "on") == "on":
            fd = solve(method="newton-fd", **kw)
            both = ok & (np.asarray(fd.status) == "ok")
            if both.any():
                diffs.append(float(np.max(np.abs(np.asarray(fd.Q)[both] / np.asarray(r.Q)[both] - 1))))
        n += int(np.size(p))
    total = float(np.sum(times))
    return {"rtol": pl.settings["solver"]["rtol"], "max_estimated_rel_error": float(np.nanmax(errs)),
            "max_diff_newton_fd": float(np.max(diffs)) if diffs else float("nan"), "n_points": n,
            "elapsed_s": {"total": total, "per_point_ms": 1e3 * total / max(n, 1)}}

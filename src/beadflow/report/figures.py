"""Figures made for the report itself (the stages' own figures are embedded as they are)."""
from __future__ import annotations

import numpy as np

from beadflow.report.build import figure_from_matplotlib


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def validity_figure(tables: dict):
    """Max strain along each predicted curve against the inlet pressure, with the flags shaded."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 3.8))
    ax, ax2 = axes
    for name, t in tables.items():
        g = t[t["point"] == "grid"].sort_values("p_inlet_Pa")
        p = g["p_inlet_Pa"].to_numpy(float)
        (line,) = ax.semilogx(p, g["max_strain"].to_numpy(float), label=name)
        st = t[t["point"] == "step"]
        ax.semilogx(st["p_inlet_Pa"], st["max_strain"], "o", ms=3.5, color=line.get_color())
        flags = np.vstack([~g["valid_small_strain"].astype(bool).to_numpy(), ~g["contact_ok"].astype(bool).to_numpy(),
                           ~g["compacted"].astype(bool).to_numpy()])
        y = list(tables).index(name)
        for k, color in enumerate(("#b23a48", "#7b2cbf", "#6b7a86")):
            bad = flags[k]
            ax2.scatter(p[bad], np.full(bad.sum(), 3 * y + k), s=8, color=color, marker="s")
            ax2.scatter(p[~bad], np.full((~bad).sum(), 3 * y + k), s=8, color="#2d6a4f", marker="s", alpha=0.35)
    ax.axhline(0.2, color="k", ls="--", lw=1)
    ax.text(ax.get_xlim()[0], 0.205, " small-strain limit 0.2", fontsize=8, va="bottom")
    ax.set_xlabel("inlet pressure P* [Pa]")
    ax.set_ylabel("max |eps_zz|")
    ax.legend(fontsize=8)
    ax.set_title("strain along the predicted curves")
    labels = []
    for name in tables:
        labels += [f"{name}: strain <= 0.2", f"{name}: wall contact", f"{name}: phi <= Phi"]
    ax2.set_yticks(range(len(labels)), labels, fontsize=7)
    ax2.set_xscale("log")
    ax2.set_xlabel("inlet pressure P* [Pa]")
    ax2.set_title("validity flags (green: holds, red/purple/grey: fails)", fontsize=9)
    fig.tight_layout()
    return figure_from_matplotlib(fig, "validity", "Validity along each predicted curve: the small-strain bound, "
                                  "wall contact and global compaction (phi <= Phi) at every grid pressure.")


def regime_map_figure(pl, ingest_out: dict, fit: dict, resolution: int = 60):
    """The (P, S) regime map at the flexible run's groups (fitted Phi, E_s) with its steps marked."""
    from beadflow.lab.scene import Scene
    from beadflow.maps import compute_map, plot_map, scene_mark

    flex = [ingest_out[r.name] for r in pl.flexible_runs]
    if not flex:
        return None, {"note": "no flexible run: a rigid tube has no finite S to place on the map"}
    run = flex[0]
    scene = Scene.load(run / "run.toml")
    E_s, Phi = fit["E_s_Pa"], fit["Phi"]
    g = scene.groups(E_s)
    m = compute_map("P-S", L=float(g["L"]), T=float(g["T"]), Phi=float(Phi), resolution=resolution,
                    executor="serial")
    mark = scene_mark(run, E_s, "P-S")
    plt = _plt()
    fig = plot_map(m, marks=[mark])
    counts = m.counts()
    data = {"plane": "P-S", "L": float(g["L"]), "T": float(g["T"]), "Phi": float(Phi), "S_run": float(g["S"]),
            "resolution": resolution, "counts": counts,
            "note": (f"Regime map in (P, S) at the sleeve run's L = {g['L']:.3g}, T = {g['T']:.3g} and the fitted "
                     f"Phi = {Phi:.4g}; the dots are {run.name}'s pressure steps at S = {g['S']:.3g} "
                     f"(E_s = {E_s:.4g} Pa).")}
    figure = figure_from_matplotlib(fig, "regime-map", data["note"])
    plt.close("all")
    return figure, data

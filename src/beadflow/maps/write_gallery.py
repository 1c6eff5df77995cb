"""Computing, drawing and writing the whole figure gallery with its ``README.md`` (``beadflow figures``)."""
from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from beadflow.fileio import write_text
from beadflow.maps import curves, plot_curves
from beadflow.maps.gallery import (CONVERGENCE_M, CONVERGENCE_N, DEFORMATION_CASES, GALLERY, MAP_TRANSECTS,
                                   convergence_data, coupled_error_data, deformation_data)
from beadflow.maps.plot_gallery import figure_convergence, figure_coupled_error, figure_deformation
from beadflow.maps.plot_regime import plot_map
from beadflow.maps.regime import Mark, compute_map
from beadflow.plotting import save_figure


# ---------------------------------------------------------------------------------------------- build
def build(out_dir, *, resolution: int = 200, n_curve: int = 80, quick: bool = False, executor: str = "process",
          workers=None, scheduler=None, bar=None, log=None) -> list:
    """Compute and write every gallery figure into ``out_dir``; returns ``[(Entry, path), ...]``.

    Parameters
    ----------
    resolution : int
        Grid points per axis of the regime maps.
    n_curve : int
        Points per flow-rate curve (and per curve of the coupled-wall comparison).
    quick : bool
        Short convergence ladders (M up to 6400, N up to 64): a smoke test of the whole gallery.
    executor, workers, scheduler :
        See :func:`beadflow.sweep.sweep`.
    bar : callable, optional
        ``bar(total, description)`` returning a context manager that yields a ``progress(k)`` callback
        (e.g. :func:`beadflow.sweep.progress_bar`); used for the maps.
    log : callable, optional
        Called with a short line before each figure.
    """
    out = Path(out_dir)
    log = log or (lambda msg: None)
    bar = bar or (lambda total, description: contextlib.nullcontext(None))
    kw = dict(executor=executor, workers=workers, scheduler=scheduler)
    entries = {e.name: e for e in GALLERY}
    done = []

    def emit(name, fig, dpi=110):
        path = save_figure(fig, out / name, dpi=dpi)
        done.append((entries[name], path))

    log("deformation and profiles")
    emit("deformation.png", figure_deformation(deformation_data()))
    log("flow-rate curves")
    emit("flow-rates.png", plot_curves.figure_flow_rates(curves.compute_flow_rates(n=n_curve, **kw)))
    emit("soft-wall.png", plot_curves.figure_soft_wall(curves.compute_soft_wall(n=max(20, (3 * n_curve) // 4), **kw)))
    emit("plateau-error.png", plot_curves.figure_plateau_error(curves.compute_plateau_error(n=n_curve + 40, **kw)))

    def regime_map(description, **map_kw):
        log(description)
        with bar(resolution * (resolution + len(map_kw.get("transects", ()))), description) as progress:
            return compute_map(resolution=resolution, progress=progress, **map_kw, **kw)

    fig1 = [Mark(S=[DEFORMATION_CASES[0][1], DEFORMATION_CASES[1][1]], load=[890.0, 890.0],
                 label="Fig. 1 (a), (b)", color="crimson")]
    star_c = [Mark(S=DEFORMATION_CASES[2][1], load=DEFORMATION_CASES[2][2], label="Fig. 1 (c)", color="magenta")]
    ls = regime_map("regime map (L, S)", plane="L-S", P=0.0)
    main = regime_map("regime map (P, S)", plane="P-S", L=0.0, transects=MAP_TRANSECTS)
    emit("regime-map.png", plot_map(main, marks=fig1, inset_map=ls), dpi=130)
    emit("regime-map-LS.png", plot_map(ls, marks=star_c), dpi=130)
    emit("regime-map-Phi0.01.png", plot_map(regime_map("regime map Phi = 0.01", plane="P-S", Phi=0.01)), dpi=130)
    emit("regime-map-T1e-7.png", plot_map(regime_map("regime map T = 1e-7", plane="P-S", T=1e-7)), dpi=130)
    log("coupled against simplified wall")
    emit("coupled-error.png", figure_coupled_error(coupled_error_data(P=np.logspace(-3, 3, n_curve), **kw)))
    log("convergence")
    ladders = dict(M=CONVERGENCE_M[:7], N=CONVERGENCE_N[:7]) if quick else {}
    emit("convergence.png", figure_convergence(convergence_data(**ladders)))
    return done


def write_readme(out_dir, done, *, command: str = "beadflow figures --out docs/figures") -> Path:
    """Write ``README.md`` in ``out_dir`` showing every figure with its caption, comparison and command."""
    lines = ["# Figure gallery", "",
             "Regenerate every figure here (a few minutes on two cores):", "", "```console", f"$ {command}", "```", "",
             "Each figure mirrors one of the paper's; the caption says what is drawn, the comparison how it "
             "matches the paper's caption and where it differs. All are dimensionless (the paper's groups "
             "P, S, L, T, Phi).", ""]
    for entry, path in done:
        lines += [f"## {entry.title}", "", f"![{entry.title}]({Path(path).name})", "",
                  f"*Paper: {entry.paper}.* {entry.caption}", "", f"**Compared with the paper.** {entry.compare}", "",
                  f"Made by `{command}`"
                  + ("" if entry.command == command else f"; on its own: `{entry.command}`") + ".",
                  ""]
    return write_text(Path(out_dir) / "README.md", "\n".join(lines))


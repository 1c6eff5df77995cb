"""Writing the flow-rate curves: the three figures and the long-form ``curves.csv`` (``beadflow curves``)."""
from __future__ import annotations

from pathlib import Path

from beadflow.fileio import write_text
from beadflow.maps.curves import compute_flow_rates, compute_plateau_error, compute_soft_wall
from beadflow.maps.plot_curves import figure_flow_rates, figure_plateau_error, figure_soft_wall
from beadflow.plotting import save_figure


def write_curves(out_dir, *, T: float = 1e-4, T_small: float = 1e-7, Phi: float = 0.05, n: int = 80,
                 executor: str = "process", workers=None, scheduler=None, progress=None, elastic_law=None,
                 permeability_law=None) -> dict:
    """Compute the curve families and write ``flow-rates.png``, ``soft-wall.png``, ``plateau-error.png`` and
    ``curves.csv`` (all families, long form) into ``out_dir``, for the laws given (default the paper's).
    Returns the paths by name."""
    import pandas as pd

    kw = dict(executor=executor, workers=workers, scheduler=scheduler, progress=progress, elastic_law=elastic_law,
              permeability_law=permeability_law)
    flow = compute_flow_rates(T=T, T_small=T_small, Phi=Phi, n=n, **kw)
    soft = compute_soft_wall(T=T, Phi=Phi, n=max(20, (3 * n) // 4), **kw)
    plat = compute_plateau_error(T=T, Phi=Phi, n=n, **kw)
    out = Path(out_dir)
    paths = {}
    for name, fig in (("flow-rates", figure_flow_rates(flow)), ("soft-wall", figure_soft_wall(soft)),
                      ("plateau-error", figure_plateau_error(plat))):
        paths[name] = save_figure(fig, out / f"{name}.png", dpi=110)
    table = pd.concat([flow["pressure"], flow["gravity"], flow["pressure_T_small"], soft["pressure"],
                       soft["gravity"], plat], ignore_index=True)
    paths["csv"] = write_text(out / "curves.csv", table.to_csv(index=False, float_format="%.12g"))
    return paths


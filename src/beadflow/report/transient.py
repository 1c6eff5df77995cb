"""Figures and tables of a time-dependent run (:class:`beadflow.model.transient.TransientResult`)."""
from __future__ import annotations

import numpy as np

from beadflow.plotting import subplots


def history_frame(r):
    """Histories at the output times: ``t, P, Q_out, Q_in, volume_change, fluid_expelled, fluid_in, length_change``."""
    import pandas as pd

    return pd.DataFrame({k: getattr(r, k) for k in ("t", "P", "Q_out", "Q_in", "volume_change", "fluid_expelled",
                                                    "fluid_in", "length_change")})


def profile_frame(r, n: int = 8):
    """Porosity profiles in long form ``t, z, phi`` at ``n`` output times spread in log time (and the last)."""
    import pandas as pd

    idx = profile_indices(r.t, n)
    rows = [pd.DataFrame({"t": r.t[i], "z": r.z, "phi": r.phi[i]}) for i in idx]
    return pd.concat(rows, ignore_index=True)


def holds_frame(r):
    """One row per hold: pressures, steady and hold-end flow, bias and settling times."""
    import pandas as pd

    rows = []
    for k, h in enumerate(r.holds):
        rows.append(dict(step=k + 1, t_start=h["t_start"], hold=h["t_end"] - h["t_start"], P_before=h["P_before"], P=h["P"],
                         Q_steady=h["Q_steady"], Q_end=h["Q_end"], bias=h["bias"],
                         settling_1pct=h["settling_time"]["1%"], settling_01pct=h["settling_time"]["0.1%"],
                         settled_01pct=h["settled"]["0.1%"]))
    return pd.DataFrame(rows)


def profile_indices(t, n):
    t = np.asarray(t, dtype=float)
    pos = t[t > 0]
    if pos.size == 0:
        return [len(t) - 1]
    targets = np.geomspace(pos.min(), t.max(), n)
    return sorted({int(np.argmin(np.abs(t - x))) for x in targets} | {len(t) - 1})


def figure(r, *, time_label: str = "t  [mu l0^2 / (k_bar E_s)]", flow_label: str = "|Q|  (dimensionless)"):
    """Flow at the outlet and inlet against time with the steady flows, and porosity profiles."""
    fig, (ax1, ax2) = subplots(1, 2, figsize=(10.0, 4.0), layout="constrained")
    pos = r.t > 0
    ax1.plot(r.t[pos], r.Q_out[pos], label="Q_out (balance)")
    ax1.plot(r.t[pos], r.Q_in[pos], label="Q_in", ls="--")
    for k, h in enumerate(r.holds):
        ax1.hlines(h["Q_steady"], max(h["t_start"], r.t[pos].min()), h["t_end"], colors="k", lw=0.8, ls=":",
                   label="steady" if k == 0 else None)
    ax1.set_xscale("log" if len(r.holds) <= 1 else "linear")
    ax1.set_xlabel(time_label)
    ax1.set_ylabel(flow_label)
    qs = [h["Q_steady"] for h in r.holds] + [float(np.nanmax(r.Q_in))]
    ax1.set_ylim(0, 1.6 * max(qs) if max(qs) > 0 else None)
    ax1.legend(loc="best", fontsize=8)
    for i in profile_indices(r.t, 6):
        ax2.plot(r.z, r.phi[i], label=f"t = {r.t[i]:.3g}")
    ax2.set_xlabel("z (0: outlet)")
    ax2.set_ylabel("phi")
    ax2.legend(loc="best", fontsize=7)
    fig.suptitle(f"transient, wall {r.wall}, est. rel. error {r.estimated_rel_error:.1e}", fontsize=9)
    return fig

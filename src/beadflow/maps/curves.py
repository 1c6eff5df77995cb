"""Flow-rate curves: Q against the load for several stiffness ratios S (the paper's results figures).

:func:`flow_curves` solves a family in one sweep and returns a long table; the ``compute_*`` functions
make the families of the paper's panels. :mod:`beadflow.maps.plot_curves` draws them and
:func:`beadflow.maps.write_curves.write_curves` computes and writes them all (``beadflow curves``).
"""
from __future__ import annotations

import numpy as np

from beadflow.errors import OptionError
from beadflow.model.result import STRAIN_LIMIT
from beadflow.model.solve import solve
from beadflow.sweep import sweep


#: Stiff walls (an intermediate plateau exists): the S of the flow-rate figure.
STIFF_S = (1e2, 1e3, 1e4, 1e5, 1e6, 1e7)


#: Soft walls that keep contact but have no plateau (the soft-wall figure).
SOFT_S = (0.2, 0.5, 1.0, 2.0, 5.0, 10.0)


#: Curves use the solver's default accuracy with a cap on the hard points near the strain limit.
INSET_S, INSET_P = 1e4, (10.0, 250.0, 800.0)
CURVE_MAX_NODES = 512


TABLE_COLUMNS = ("family", "S", "P", "L", "T", "Phi", "Q", "Q_darcy", "Q_plateau", "Q_asymptotic", "max_strain",
                 "contact_ok", "compacted", "regime", "status", "shown")


def flow_curves(S, load, *, along: str = "P", P: float = 0.0, L: float = 0.0, T: float = 1e-4, Phi: float = 0.05,
                wall: str = "membrane", strain_limit: float = STRAIN_LIMIT, require_contact: bool = False,
                rtol: float | None = None, max_nodes: int = CURVE_MAX_NODES, family: str = "",
                executor: str = "process", workers: int | None = None, scheduler=None, progress=None,
                elastic_law=None, permeability_law=None):
    """Q against the load (``P`` or ``L``) for each S, as a long table.

    Parameters
    ----------
    S : sequence of float
        Stiffness ratios, one curve each.
    load : array_like
        Values of the load along the curves (increasing).
    along : {"P", "L"}
        The varied group; the other keeps its fixed value ``P`` or ``L``.
    T, Phi, wall :
        Other groups and the wall model.
    strain_limit : float
        Curves stop before the first point whose max strain exceeds this (the paper's 0.2).
    require_contact : bool
        Stop also where the contact condition fails (admissible solutions only).
    rtol, max_nodes :
        Solver accuracy (default the solver's) and resolution cap.
    family : str
        A label stored in the ``family`` column.
    executor, workers, scheduler, progress :
        See :func:`beadflow.sweep.sweep`.
    elastic_law, permeability_law : str, optional
        The laws (``power:n=1.5``, ...; default the paper's closure).

    Returns
    -------
    pandas.DataFrame
        One row per (S, load) point with :data:`TABLE_COLUMNS`; ``shown`` marks the part of each curve
        before it stops (strain limit, no solution, or contact failure).
    """
    import pandas as pd

    if along not in ("P", "L"):
        raise OptionError("along", along, ("P", "L"))
    S = np.asarray(S, dtype=float).ravel()
    load = np.asarray(load, dtype=float).ravel()
    groups = {"P": P, "L": L}
    groups[along] = load[:, None]
    r = sweep(groups["P"], L=groups["L"], S=S[None, :], T=T, Phi=Phi, wall=wall, rtol=rtol, max_nodes=max_nodes,
              executor=executor, workers=workers, scheduler=scheduler, progress=progress, elastic_law=elastic_law,
              permeability_law=permeability_law)
    ok = np.asarray(r.status) == "ok"
    with np.errstate(invalid="ignore"):
        good = ok & (np.asarray(r.max_strain, dtype=float) <= strain_limit)
    if require_contact:
        good &= np.asarray(r.contact_ok, dtype=bool)
    shown = np.cumprod(good, axis=0).astype(bool)  # up to the first bad point of each curve
    cols = {}
    for name in TABLE_COLUMNS[1:-1]:
        cols[name] = np.ravel(np.broadcast_to(np.asarray(getattr(r, name)), (load.size, S.size)).T)
    df = pd.DataFrame(cols)
    df.insert(0, "family", family)
    df["shown"] = np.ravel(shown.T)
    return df


def chi_profiles(P, S, *, L=0.0, T=1e-4, Phi=0.05, **laws) -> dict:
    """``z``, ``chi(z)`` (one row per point) and ``Q`` of a few points: one batch solve with profiles."""
    r = solve(np.asarray(P, dtype=float), L=L, S=S, T=T, Phi=Phi, profiles=True, errors="flag", **laws)
    return {"z": np.asarray(r.z), "chi": np.asarray(r.profiles["chi"]), "Q": np.asarray(r.Q)}


def compute_flow_rates(*, S=STIFF_S, P=None, T: float = 1e-4, T_small: float = 1e-7, Phi: float = 0.05,
                       n: int = 80, executor: str = "process", workers=None, scheduler=None, progress=None,
                       **laws) -> dict:
    """Data of the flow-rate figure: Q-P at ``T``, Q-L at P = 0, Q-P at ``T_small``, inset profiles
    (``laws``: ``elastic_law``, ``permeability_law``)."""
    P = np.logspace(-3, 6, n) if P is None else np.asarray(P, dtype=float)
    kw = dict(T=T, Phi=Phi, executor=executor, workers=workers, scheduler=scheduler, progress=progress, **laws)
    data = {
        "pressure": flow_curves(S, P, along="P", family="pressure", **kw),
        "gravity": flow_curves(S, 2.0 * P, along="L", family="gravity", **kw),
        "pressure_T_small": flow_curves(S, P, along="P", family=f"pressure T={T_small:g}",
                                        **{**kw, "T": T_small}),
    }
    data["inset"] = dict(S=INSET_S, P=np.asarray(INSET_P), **chi_profiles(INSET_P, INSET_S, T=T, Phi=Phi, **laws))
    return data


def compute_soft_wall(*, S=SOFT_S, T: float = 1e-4, Phi: float = 0.05, n: int = 60, executor: str = "process",
                      workers=None, scheduler=None, progress=None, **laws) -> dict:
    """Data of the soft-wall figure: Q-P (L = 0) and Q-L (P = 0), admissible solutions only, and the chi(z)
    profiles at the last shown point of each curve (the insets)."""
    kw = dict(T=T, Phi=Phi, require_contact=True, executor=executor, workers=workers, scheduler=scheduler,
              progress=progress, **laws)
    data = {"pressure": flow_curves(S, np.logspace(-3, 0.5, n), along="P", family="soft pressure", **kw),
            "gravity": flow_curves(S, np.logspace(-3, 0.7, n), along="L", family="soft gravity", **kw)}
    for key, along in (("pressure", "P"), ("gravity", "L")):
        last = data[key][data[key].shown].groupby("S").tail(1)
        loads = {"P": last.P.to_numpy(), "L": last.L.to_numpy()}
        data[key + "_inset"] = dict(S=last.S.to_numpy(), load=loads[along],
                                    **chi_profiles(loads["P"], last.S.to_numpy(), L=loads["L"], T=T, Phi=Phi, **laws))
    return data


def compute_plateau_error(*, S=STIFF_S[1:], T: float = 1e-4, Phi: float = 0.05, n: int = 100, **kw):
    """Q-P curves for the relative distance to Hewitt's plateau (stopped at the strain limit)."""
    return flow_curves(S, np.logspace(-2, 6, n), along="P", T=T, Phi=Phi, family="plateau error", **kw)


def curve_points(n: int = 80) -> int:
    """Number of solves :func:`write_curves` makes (for a progress bar)."""
    soft = max(20, (3 * n) // 4)
    return 3 * n * len(STIFF_S) + 2 * soft * len(SOFT_S) + n * (len(STIFF_S) - 1)


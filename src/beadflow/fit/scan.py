"""The coarse chi-square scan that starts the fit (rigid closed form, log-spaced ``Phi x E_s`` grid)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from beadflow.fit.data import Design
from beadflow.fit.flow import flow_rate


@dataclass(frozen=True)
class Scan:
    """The coarse chi-square grid that starts the fit (rigid closed form for every run).

    ``exponents``: the law's exponents of this grid (``{"n": ...}``, ``{"n": ..., "m": ...}``; empty for the
    paper's closure); a law's fit keeps the best of its grids.
    """

    Phi: np.ndarray
    E_s: np.ndarray
    chi_square: np.ndarray  # (len(Phi), len(E_s))
    exponents: dict = field(default_factory=dict)

    @property
    def best(self) -> tuple:
        i, j = np.unravel_index(np.nanargmin(self.chi_square), self.chi_square.shape)
        return float(self.Phi[i]), float(self.E_s[j])

    @property
    def on_edge(self) -> bool:
        i, j = np.unravel_index(np.nanargmin(self.chi_square), self.chi_square.shape)
        return i in (0, len(self.Phi) - 1) or j in (0, len(self.E_s) - 1)

    def describe(self) -> dict:
        Phi, E_s = self.best
        return {"Phi_range": [float(self.Phi[0]), float(self.Phi[-1])], "E_s_Pa_range": [float(self.E_s[0]),
                float(self.E_s[-1])], "shape": list(self.chi_square.shape), "best_Phi": Phi, "best_E_s_Pa": E_s,
                "best_chi_square": float(np.nanmin(self.chi_square)), "on_edge": self.on_edge,
                "model": "rigid closed form", **({"exponents": dict(self.exponents)} if self.exponents else {})}

    def table(self) -> pd.DataFrame:
        P, E = np.meshgrid(self.Phi, self.E_s, indexing="ij")
        t = pd.DataFrame({"Phi": P.ravel(), "E_s_Pa": E.ravel(), "chi_square": self.chi_square.ravel()})
        for k, v in self.exponents.items():
            t[k] = v
        return t

    @classmethod
    def from_table(cls, table: pd.DataFrame) -> "Scan":
        """The scan back from its :meth:`table` (``scan.csv``)."""
        Phi = pd.unique(table["Phi"].to_numpy(float))
        E_s = pd.unique(table["E_s_Pa"].to_numpy(float))
        exponents = {k: float(table[k].iloc[0]) for k in ("n", "m") if k in table}
        return cls(Phi=Phi, E_s=E_s, chi_square=table["chi_square"].to_numpy(float).reshape(Phi.size, E_s.size),
                   exponents=exponents)


def scan_chi_square(design: Design, Phi_range=(0.01, 0.7), E_s_range=(1e2, 1e7), shape=(48, 51), *,
                    progress=None, exponents=None) -> Scan:
    """Chi-square of the rigid closed form on a log-spaced ``Phi x E_s`` grid.

    One vectorised evaluation per ``Phi`` row (over every ``E_s`` and step); ``progress()``, if given, is
    called after each row. ``exponents`` (``{"n": ...}`` and ``"m"``): the law's, as
    :func:`beadflow.fit.model.law_specs` (default the paper's closure).
    """
    from beadflow.fit.model import law_specs

    exponents = dict(exponents or {})
    laws = law_specs(**exponents)
    Phi = np.geomspace(*Phi_range, shape[0])
    E_s = np.geomspace(*E_s_range, shape[1])
    chi2 = np.empty((Phi.size, E_s.size))
    for i, phi in enumerate(Phi):
        q = flow_rate(design.p, phi, E_s[:, None], design.weight, design.conductance, **laws)
        chi2[i] = np.sum(((design.q - q) / design.sigma) ** 2, axis=-1)
        if progress is not None:
            progress()
    return Scan(Phi=Phi, E_s=E_s, chi_square=np.where(np.isfinite(chi2), chi2, np.nan), exponents=exponents)


__all__ = ["Scan", "scan_chi_square"]

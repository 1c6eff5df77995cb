"""A run's physical description (``run.toml``) as SI floats, and its dimensionless groups.

Every dimensional value in ``run.toml`` is a string with units, parsed with the one pint registry
of :mod:`beadflow.units`; a missing key, a bare number or a wrong unit stops with an
:class:`~beadflow.errors.InputError` naming the file and the key. The folder and key layout is the
data contract (``docs/data-contract.md``); optional extras are listed in :data:`KEYS`.

Groups (paper, eq. nondimscheme and the definitions after it), for a skeleton modulus ``E_s``:

* ``P = P*/E_s`` with ``P*`` the inlet pressure above the outlet (controller + reservoir head);
* ``L = rho g l0 / E_s``;
* ``S = E_b t_w / (E_s r0)``;
* ``T = eps^4 (t_w/r0)^2 / (12 (1 - nu_b^2))``, ``eps = r0/l0``;
* permeability scale ``k_bar = r_b^2 / C_KC`` (``r_b`` the bead radius; ``C_KC = 150``, the paper's, by default,
  or a named convention of :data:`PERMEABILITY_CONVENTIONS`: see :meth:`Scene.permeability_reading`);
* flow ``Q* = Q k_bar E_s r0^2 / (mu l0)`` (``Q`` the model's dimensionless flow rate, pi included).
"""
from __future__ import annotations

import datetime as dt
import hashlib
import os
import posixpath
import unicodedata
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from beadflow.errors import InputError
from beadflow.fileio import read_regular
from beadflow.lab.fluid import water_properties
from beadflow.tomlread import TomlReader, parse
from beadflow.units import to_si

#: Standard gravity (m/s^2).
G_STANDARD = 9.80665
#: Kozeny-Carman constant of the paper's permeability scale ``k_bar = r_b^2 / 150``.
KOZENY_CARMAN = 150.0
#: Named constants ``C`` of ``k_bar = r_b^2 / C`` (``[bed] kozeny_carman = "carman"``): the paper's
#: ``r_b^2/150`` (with the bead *radius*; the default, for reproducing the paper), Carman's
#: ``d^2/180 = r_b^2/45`` and Ergun's ``d^2/150 = r_b^2/37.5`` (with the diameter ``d = 2 r_b``: 3.3 and 4
#: times the paper's permeability). The relaxation fit's factor on ``k_bar`` measures which one a bed follows.
PERMEABILITY_CONVENTIONS = {"paper": KOZENY_CARMAN, "carman": 45.0, "ergun": 37.5}
_CONVENTION_TEXT = {"paper": "the paper's r_b^2/150", "carman": "Carman's d^2/180 = r_b^2/45",
                    "ergun": "Ergun's d^2/150 = r_b^2/37.5"}

#: Known tables and keys of ``run.toml``: ``True`` required, ``False`` optional.
KEYS = {
    "run": {"id": True, "wall": True, "date": True, "notes": False},
    "files": {"pressure": True, "balance": True},
    "clock": {"pressure_start": True, "balance_offset": False, "balance_start": False},
    "pressure": {"read_column": True, "target_column": False},
    "bed": {"height": True, "diameter": True, "bead_diameter": True, "kozeny_carman": False},
    "wall": {"youngs_modulus": True, "thickness": True, "poisson_ratio": True},
    "reservoir": {"inner_diameter": True, "initial_level_above_bed_top": True, "refilled": True},
    "fluid": {"temperature": True, "density": False, "viscosity": False},
    "protocol": {"settle": False, "min_step": False, "min_window": False},
    "dialect": {"pressure": False, "balance": False, "pressure_delimiter": False, "pressure_decimal": False,
                "balance_delimiter": False, "balance_decimal": False, "balance_time_column": False,
                "balance_mass_column": False},
}
#: Tables that may be left out: ``wall`` (rigid runs, and until groups are asked for),
#: ``protocol`` and ``dialect``.
OPTIONAL_TABLES = ("wall", "protocol", "dialect")
WALLS = ("rigid", "flexible")
DEFAULTS = {"protocol.settle": "10 s", "protocol.min_step": "1 mbar", "protocol.min_window": "5 s",
            "clock.balance_offset": "0 s"}


@dataclass(frozen=True)
class Scene:
    """The physical description of one run, in SI units.

    Attributes
    ----------
    run_id, wall : str
        ``[run] id`` and ``wall`` (``"rigid"`` or ``"flexible"``).
    l0, r0 : float
        Bed height and bed radius (channel diameter / 2), m.
    r_b : float
        Bead radius (bead diameter / 2), m.
    kozeny_carman : float
        Constant ``C_KC`` of ``k_bar = r_b^2 / C_KC``.
    E_b, t_w, nu_b : float or None
        Wall Young's modulus (Pa), thickness (m) and Poisson ratio; None without ``[wall]``.
    reservoir_diameter, level0 : float
        Reservoir inner diameter and initial water level above the bed top, m.
    refilled : bool
        The reservoir is kept topped up (its level does not fall).
    temperature, rho, mu : float
        Fluid temperature (K), density (kg/m^3) and viscosity (Pa s).
    settle, min_window : float
        Time excluded after each pressure change, and the shortest usable window, s.
    min_step : float
        Smallest pressure change that counts as a new step, Pa.
    pressure_start : datetime.datetime
        Local time of the pressure export's ``Time [s] = 0``.
    balance_offset : float
        Added to balance time stamps to put them on the pressure clock, s.
    balance_start : datetime.datetime or None
        Origin of relative (numeric) balance time stamps; default ``pressure_start``.
    """

    run_id: str
    wall: str
    date: str
    pressure_file: str
    balance_file: str
    pressure_start: dt.datetime
    read_column: str
    l0: float
    r0: float
    r_b: float
    reservoir_diameter: float
    level0: float
    refilled: bool
    temperature: float
    rho: float
    mu: float
    notes: str | None = None
    target_column: str | None = None
    balance_offset: float = 0.0
    balance_start: dt.datetime | None = None
    kozeny_carman: float = KOZENY_CARMAN
    E_b: float | None = None
    t_w: float | None = None
    nu_b: float | None = None
    settle: float = 10.0
    min_step: float = 100.0
    min_window: float = 5.0
    dialect: dict = field(default_factory=dict)
    source: Path | None = None
    extra_tables: tuple = ()
    g: float = G_STANDARD
    source_sha256: str | None = field(default=None, compare=False)
    source_bytes: bytes | None = field(default=None, compare=False, repr=False)

    # ---------------------------------------------------------------- construction
    @classmethod
    def load(cls, path) -> "Scene":
        """Read ``path`` (a ``run.toml`` or a run folder holding one).

        Raises
        ------
        InputError
            The folder or file does not exist, the TOML is malformed, or a key is missing or wrong.
        """
        path = Path(path)
        if path.is_dir():
            path = path / "run.toml"
        if not path.exists():
            where = path.parent if path.name == "run.toml" and not path.parent.exists() else path
            raise InputError("no such file or folder", path=where)
        data = read_regular(path, "a run.toml")  # read once: the bytes parsed are the bytes hashed and copied
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            raise InputError("run.toml must be UTF-8 text", path=path) from None
        scene = cls.from_dict(parse(text, path), source=path, text=text)
        return _replace(scene, source_sha256=hashlib.sha256(data).hexdigest(), source_bytes=data)

    @classmethod
    def from_dict(cls, data: dict, source=None, *, text: str | None = None) -> "Scene":
        """Build a scene from the parsed TOML tables ``data``; ``source`` (and its ``text``, for line
        numbers) names the file in errors."""
        r = reader(data, source, text=text)
        wall = r.text("run.wall")
        if wall not in WALLS:
            raise r.error(f"wall = {wall!r}; allowed: {', '.join(WALLS)}", "run.wall")
        kw = {}
        if "wall" in data:
            kw["E_b"] = r.positive("wall.youngs_modulus", "[pressure]")
            kw["t_w"] = r.positive("wall.thickness", "[length]")
            nu = r.quantity("wall.poisson_ratio", "[dimensionless]")
            if not (-1.0 < nu <= 0.5):
                raise r.error(f"poisson_ratio = {nu:g}; need -1 < nu <= 0.5", "wall.poisson_ratio")
            kw["nu_b"] = nu
        temperature = r.positive("fluid.temperature", "[temperature]")
        rho = r.positive("fluid.density", "[density]", required=False)
        mu = r.positive("fluid.viscosity", "[viscosity]", required=False)
        if rho is None or mu is None:
            rho_w, mu_w = water_properties(temperature, path=source)
            rho = rho_w if rho is None else rho
            mu = mu_w if mu is None else mu
        diameter = r.positive("bed.diameter", "[length]")
        bead = r.positive("bed.bead_diameter", "[length]")
        if bead >= diameter:
            raise r.error("bead_diameter is not smaller than the bed diameter", "bed.bead_diameter")
        kc = r.raw("bed.kozeny_carman", required=False)
        if isinstance(kc, str) and kc.strip().lower() in PERMEABILITY_CONVENTIONS:
            kc = PERMEABILITY_CONVENTIONS[kc.strip().lower()]
        elif isinstance(kc, str) and not any(ch.isdigit() for ch in kc):
            raise r.error(f"kozeny_carman = {kc!r}; a number or one of {', '.join(PERMEABILITY_CONVENTIONS)}",
                          "bed.kozeny_carman")
        else:
            kc = r.quantity("bed.kozeny_carman", "[dimensionless]", required=False)
        if kc is not None and not kc > 0:
            raise r.error(f"kozeny_carman = {kc:g}; need > 0", "bed.kozeny_carman")
        level0 = r.quantity("reservoir.initial_level_above_bed_top", "[length]")
        dialect = {k: r.text(f"dialect.{k}") for k in KEYS["dialect"] if k in data.get("dialect", {})}
        return cls(
            run_id=run_id(r), wall=wall, date=r.text("run.date"),
            notes=r.text("run.notes", required=False),
            pressure_file=run_file(r, "files.pressure"), balance_file=run_file(r, "files.balance"),
            pressure_start=r.datetime("clock.pressure_start"),
            balance_offset=r.quantity("clock.balance_offset", "[time]"),
            balance_start=r.datetime("clock.balance_start", required=False),
            read_column=r.text("pressure.read_column"), target_column=r.text("pressure.target_column", required=False),
            l0=r.positive("bed.height", "[length]"), r0=diameter / 2.0, r_b=bead / 2.0,
            kozeny_carman=KOZENY_CARMAN if kc is None else kc,
            reservoir_diameter=r.positive("reservoir.inner_diameter", "[length]"), level0=level0,
            refilled=r.boolean("reservoir.refilled"),
            temperature=temperature, rho=rho, mu=mu,
            settle=r.nonnegative("protocol.settle", "[time]", required=True),
            min_step=r.positive("protocol.min_step", "[pressure]"),
            min_window=r.positive("protocol.min_window", "[time]"),
            dialect=dialect, source=Path(source) if source is not None else None,
            extra_tables=tuple(sorted(k for k in data if k not in KEYS)), **kw,
        )

    # ---------------------------------------------------------------- files
    @property
    def run_dir(self) -> Path:
        """The folder of ``run.toml`` (where the log files are looked up)."""
        if self.source is None:
            raise InputError("this scene was not loaded from a file, so its log files cannot be found")
        return self.source.parent

    @property
    def pressure_path(self) -> Path:
        return self.run_dir / self.pressure_file

    @property
    def balance_path(self) -> Path:
        return self.run_dir / self.balance_file

    # ---------------------------------------------------------------- geometry and scales
    @property
    def eps(self) -> float:
        """Aspect ratio ``r0 / l0``."""
        return self.r0 / self.l0

    @property
    def k_bar(self) -> float:
        """Permeability scale ``r_b^2 / C_KC`` (m^2)."""
        return self.r_b**2 / self.kozeny_carman

    @property
    def permeability_convention(self) -> str:
        """The name of :data:`PERMEABILITY_CONVENTIONS` whose constant ``C_KC`` is, or ``"custom"``."""
        return next((k for k, v in PERMEABILITY_CONVENTIONS.items() if v == self.kozeny_carman), "custom")

    def permeability_reading(self, k_factor: float) -> str:
        """What a fitted factor on ``k_bar`` (the relaxation fit's) says about the permeability constant.

        The factor ``f`` makes the bed's constant ``C_KC / f``; the sentence names it and the nearest
        named convention, e.g. ``"f = 3.4 on the paper's r_b^2/150: the bed's k = r_b^2/44, nearest
        Carman's d^2/180 = r_b^2/45 (factor 3.33)"``.
        """
        f = float(k_factor)
        if not (np.isfinite(f) and f > 0):
            return f"f = {f:g}: no permeability constant"
        C = self.kozeny_carman / f
        name = min(PERMEABILITY_CONVENTIONS, key=lambda k: abs(np.log(PERMEABILITY_CONVENTIONS[k] / C)))
        ours = self.permeability_convention
        base = _CONVENTION_TEXT[ours] if ours != "custom" else f"r_b^2/{self.kozeny_carman:.4g}"
        return (f"f = {f:.3g} on {base}: the bed's k = r_b^2/{C:.3g}, nearest {_CONVENTION_TEXT[name]} "
                f"(factor {self.kozeny_carman / PERMEABILITY_CONVENTIONS[name]:.3g})")

    @property
    def reservoir_area(self) -> float:
        """Reservoir cross-section (m^2)."""
        return np.pi * self.reservoir_diameter**2 / 4.0

    @property
    def bed_volume(self) -> float:
        """Undeformed bed volume ``pi r0^2 l0`` (m^3)."""
        return np.pi * self.r0**2 * self.l0

    @property
    def has_wall_properties(self) -> bool:
        return self.E_b is not None

    @property
    def model_wall(self) -> str:
        """The model's wall for this run: ``"rigid"`` or ``"membrane"``."""
        return "rigid" if self.wall == "rigid" else "membrane"

    def time_scale(self, E_s) -> float:
        """``mu l0^2 / (k_bar E_s)`` in seconds: the model's unit of time for this scene and ``E_s`` (Pa)."""
        E_s = float(E_s)
        if not E_s > 0:
            raise InputError(f"E_s must be positive, got {E_s:g} Pa")
        return self.mu * self.l0**2 / (self.k_bar * E_s)

    def head_pressure(self, level):
        """Hydrostatic pressure ``rho g level`` (Pa) of a water level (m) above the bed top."""
        return _out(self.rho * self.g * np.asarray(level, dtype=float))

    # ---------------------------------------------------------------- groups
    def P(self, p_inlet, E_s):
        """``P = P*/E_s`` for inlet pressures ``p_inlet`` (Pa) and skeleton modulus ``E_s`` (Pa); broadcasts."""
        return _out(np.asarray(p_inlet, dtype=float) / _modulus(E_s))

    def L(self, E_s):
        """Gravity group ``rho g l0 / E_s``."""
        return _out(self.rho * self.g * self.l0 / _modulus(E_s))

    def S(self, E_s):
        """Wall stiffness group ``E_b t_w / (E_s r0)``; InputError without ``[wall]``."""
        self._need_wall("S")
        return _out(self.E_b * self.t_w / (_modulus(E_s) * self.r0))

    def T(self):
        """Bending group ``eps^4 (t_w/r0)^2 / (12 (1 - nu_b^2))``; InputError without ``[wall]``."""
        self._need_wall("T")
        return self.eps**4 * (self.t_w / self.r0) ** 2 / (12.0 * (1.0 - self.nu_b**2))

    def groups(self, E_s, p_inlet=None) -> dict:
        """The model's groups for ``E_s``: ``L`` always, ``P`` when ``p_inlet`` (Pa) is given, ``S`` and ``T``
        when the run has wall properties (a flexible run without ``[wall]`` raises InputError)."""
        if self.wall == "flexible":
            self._need_wall("S and T")
        out = {} if p_inlet is None else {"P": self.P(p_inlet, E_s)}
        out["L"] = self.L(E_s)
        if self.has_wall_properties:
            out["S"] = self.S(E_s)
            out["T"] = self.T()
        return out

    def model_inputs(self, E_s, p_inlet) -> dict:
        """Keyword arguments for :func:`beadflow.solve` (add ``Phi``): groups plus ``wall``.

        >>> r = beadflow.solve(**scene.model_inputs(2.5e4, p_inlet), Phi=0.15)  # doctest: +SKIP
        """
        g = self.groups(E_s, p_inlet)
        if self.wall == "rigid":
            g.pop("S", None)
            g.pop("T", None)
        return {**g, "wall": self.model_wall}

    def flow_scale(self, E_s):
        """``k_bar E_s r0^2 / (mu l0)`` (m^3/s): the dimensional flow of ``Q = 1``."""
        return _out(self.k_bar * _modulus(E_s) * self.r0**2 / (self.mu * self.l0))

    def dimensional_flow(self, Q, E_s):
        """``Q* = Q k_bar E_s r0^2 / (mu l0)``: model flow ``Q`` to m^3/s."""
        return _out(np.asarray(Q, dtype=float) * self.flow_scale(E_s))

    def dimensionless_flow(self, q, E_s):
        """Inverse of :meth:`dimensional_flow`: ``q`` (m^3/s) to the model's ``Q``."""
        return _out(np.asarray(q, dtype=float) / self.flow_scale(E_s))

    def _need_wall(self, what: str) -> None:
        if not self.has_wall_properties:
            raise InputError(f"{what} need the wall's youngs_modulus, thickness and poisson_ratio; "
                             f"add a [wall] table", path=self.source, key="wall")

    def describe(self) -> dict:
        """The scene as JSON-ready SI values (for provenance)."""
        d = asdict(self)
        d.pop("source_bytes")
        d["pressure_start"] = self.pressure_start.isoformat()
        d["balance_start"] = self.balance_start.isoformat() if self.balance_start else None
        d["source"] = str(self.source) if self.source else None
        d["extra_tables"] = list(self.extra_tables)
        d["k_bar"] = self.k_bar
        return d


def _modulus(E_s):
    E = np.asarray(E_s, dtype=float)
    if np.any(~np.isfinite(E)) or np.any(E <= 0):
        raise InputError(f"E_s must be positive and finite, got {E_s!r}")
    return E


def _out(x):
    x = np.asarray(x, dtype=float)
    return x.item() if x.ndim == 0 else x


def reader(data: dict, source, *, keys=None, optional=OPTIONAL_TABLES, defaults=None, text=None) -> TomlReader:
    """A :class:`~beadflow.tomlread.TomlReader` for ``run.toml``-style tables (pint units; the ``KEYS`` schema
    and ``DEFAULTS`` unless given)."""
    return TomlReader(data, source, KEYS if keys is None else keys, optional=optional,
                      defaults=DEFAULTS if defaults is None else defaults, text=text, units=to_si)


def _replace(scene: "Scene", **changes) -> "Scene":
    import dataclasses

    return dataclasses.replace(scene, **changes)


def control_characters(text: str) -> list:
    """The control characters (Unicode category Cc: C0, DEL, C1) in ``text``, as ``U+XXXX`` strings."""
    return [f"U+{ord(c):04X}" for c in text if unicodedata.category(c) == "Cc"]


def run_id(r: TomlReader, key: str = "run.id") -> str:
    """``[run] id``: any text (kept as data), but no control characters, since run ids name folders."""
    value = r.text(key)
    bad = control_characters(value)
    if bad:
        raise r.error(f"contains the control character {bad[0]}; run ids name output folders, so they may hold "
                      f"any text but control characters", key)
    return value


def run_file(r: TomlReader, key: str) -> str:
    """A ``[files]`` entry: a relative path that stays inside the run folder (``logs/p.txt``, not ``../x``
    nor ``/etc/x``), as the data contract says."""
    value = r.raw(key)
    if not isinstance(value, str) or not value.strip():
        raise r.error(f"expected a file name inside the run folder, got {value!r}", key)
    if control_characters(value):
        raise r.error(f"expected a file name inside the run folder, got {value!r} (control characters)", key)
    posix = value.replace("\\", "/")
    norm = posixpath.normpath(posix)
    if posixpath.isabs(posix) or os.path.isabs(value) or (len(posix) > 1 and posix[1] == ":") or norm == ".." \
            or norm.startswith("../") or norm == ".":
        raise r.error(f"{value!r} is not inside the run folder; give a path relative to the folder of run.toml "
                      f"(such as 'pressure.txt' or 'logs/pressure.txt')", key)
    return norm

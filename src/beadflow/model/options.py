"""The model's options table: every physical effect and numerical choice, validated, with defaults.

Each effect has an explicit "off" variant: a rigid tube is the ``rigid`` wall, gravity ``off`` drops
``L``, bending ``off`` is the ``T -> 0`` limit (zero-width clamping layers). Unknown keys and values are
refused with the list of what is allowed. The scene-level effects (:data:`EFFECTS`, each ``auto``,
``on`` or ``off``) are declared here too, so that the pipeline's schema and stage keys derive from one
table; the ``auto`` rules live in :mod:`beadflow.lab.effects`.
"""
from __future__ import annotations

from beadflow.errors import OptionError
from beadflow.model import lawspec
from beadflow.model.lawspec import ELASTIC_SPELLINGS, PERMEABILITY_SPELLINGS

#: option -> (default, allowed values). The laws are spellings (``power:n=1.5``, see
#: :mod:`beadflow.model.laws`) or instances of the law classes.
OPTIONS: dict[str, tuple[str, tuple[str, ...]]] = {
    "wall": ("membrane", ("rigid", "membrane", "coupled")),
    "method": ("kirchhoff", ("kirchhoff", "newton-fd")),
    "gravity": ("on", ("on", "off")),
    "bending": ("on", ("on", "off")),
    "chi_form": ("auto", ("auto", "exact", "boundary-layer")),
    "elastic_law": ("mackenzie", ELASTIC_SPELLINGS),
    "permeability_law": ("kozeny-carman", PERMEABILITY_SPELLINGS),
}
#: The law options, whose spellings :mod:`beadflow.model.lawspec` reads.
LAW_OPTIONS = tuple(lawspec.KINDS)

#: Default requested relative tolerance on Q per method (newton-fd: the paper's grid tolerance).
DEFAULT_RTOL = {"kirchhoff": 1e-8, "newton-fd": 1e-4}


class Options(dict):
    """A validated options table.

    >>> Options(wall="rigid")["wall"]
    'rigid'
    >>> Options(wal="rigid")
    Traceback (most recent call last):
    ...
    beadflow.errors.OptionError: unknown option 'wal'; allowed: wall, method, gravity, bending, chi_form, elastic_law, permeability_law
    """

    def __init__(self, **given):
        super().__init__({k: v[0] for k, v in OPTIONS.items()})
        for key, value in given.items():
            if value is None:
                continue
            if key not in OPTIONS:
                raise OptionError(key, value, list(OPTIONS), message=f"unknown option '{key}'")
            default, allowed = OPTIONS[key]
            if key in LAW_OPTIONS:
                self[key] = lawspec.canonical(value, key) if isinstance(value, str) else value
                continue
            if isinstance(value, bool) and set(allowed) == {"on", "off"}:
                value = "on" if value else "off"
            if value not in allowed:
                raise OptionError(key, value, allowed)
            self[key] = value

    def describe(self) -> dict:
        """JSON-ready copy (laws by name)."""
        return {k: (v if isinstance(v, str) else getattr(v, "name", repr(v))) for k, v in self.items()}

    def effects(self) -> dict:
        """The physical effects used, as the result records them."""
        return {
            "wall": self["wall"],
            "gravity": self["gravity"],
            "bending": self["bending"] if self["wall"] != "rigid" else "n/a",
            "chi_phi_coupling": "on" if self["wall"] == "coupled" else "off",
            "elastic_law": self.describe()["elastic_law"],
            "permeability_law": self.describe()["permeability_law"],
        }


#: The optional physical effects of a scene, in the order they are decided: name -> what it adds.
#: Each is ``auto``, ``on`` or ``off`` (:data:`SETTINGS`); the pipeline's ``[effects]`` table is built from this.
EFFECTS: dict[str, str] = {
    "wall_compliance": "elastic sleeve vs rigid tube",
    "gravity": "the bed's own weight",
    "bending": "membrane bending at the collars",
    "coupling": "chi-phi coupling (full membrane equation)",
    "transient": "time-dependent relaxation within each held step",
}
SETTINGS = ("auto", "on", "off")

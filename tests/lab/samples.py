"""Scenes and synthetic runs shared by the lab tests (paper set-up, short protocols)."""
from __future__ import annotations

import copy
import dataclasses
import json

from beadflow.lab.simulate import Simulation, simulate

RUN_TABLES = {
    "run": {"id": "rigid-test", "wall": "rigid", "date": "2025-03-14"},
    "files": {"pressure": "pressure.txt", "balance": "balance.txt"},
    "clock": {"pressure_start": "2025-03-14T10:00:00"},
    "pressure": {"read_column": "Kenobi Ch. 1(Read)"},
    "bed": {"height": "91 mm", "diameter": "20 mm", "bead_diameter": "1.5 mm"},
    "reservoir": {"inner_diameter": "100 mm", "initial_level_above_bed_top": "150 mm", "refilled": False},
    "fluid": {"temperature": "21 degC"},
    "protocol": {"settle": "10 s"},
}
WALL = {"youngs_modulus": "2.1 MPa", "thickness": "1 mm", "poisson_ratio": 0.5}
REALISTIC = {"settling": True, "drops": "50 mg", "unstable": "0.1 s", "resolution": "1 mg", "noise": "2 mg",
             "emptying": "40 g", "controller_noise": "0.3 mbar", "overshoot": 0.05, "clock_offset": "2.5 s",
             "jitter": "3 ms"}
TRUE = {"Phi": 0.15, "E_s": "2.5e4 Pa"}


def tables(kind="rigid", **changes):
    """``run.toml`` tables of the paper's set-up; ``changes`` maps ``"table.key"`` to a value (None deletes)."""
    t = copy.deepcopy(RUN_TABLES)
    if kind == "flexible":
        t["run"].update(id="flexible-test", wall="flexible")
        t["wall"] = dict(WALL)
    for key, value in changes.items():
        table, _, name = key.rpartition(".")
        if value is None:
            (t.get(table, {}) if table else t).pop(name, None)
        elif table:
            t.setdefault(table, {})[name] = value
        else:
            t[name] = value
    return t


def scene_tables(kind="rigid", artefacts=REALISTIC, pressures=None, changes=None, **simulate_keys):
    """A scene file's tables: the run (with ``changes`` as in :func:`tables`) plus ``[simulate]``."""
    t = tables(kind, **(changes or {}))
    sim = {**TRUE, "seed": 1, "hold": "30 s"}
    if pressures is None:
        sim.update(start="20 mbar", stop="2000 mbar" if kind == "rigid" else "300 mbar", steps=10)
    else:
        sim["pressures"] = list(pressures)
    sim.update(simulate_keys)
    sim["artefacts"] = dict(artefacts)
    t["simulate"] = sim
    return t


def toml_text(tables: dict) -> str:
    """Serialise nested tables (strings, numbers, booleans, lists) to TOML."""
    out = []

    def emit(prefix, table):
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict)}
        out.append(f"[{prefix}]")
        out.extend(f"{k} = {_value(v)}" for k, v in scalars.items())
        out.append("")
        for k, v in table.items():
            if isinstance(v, dict):
                emit(f"{prefix}.{k}", v)

    for name, table in tables.items():
        emit(name, table)
    return "\n".join(out)


def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return json.dumps(v)


def make_simulation(kind="rigid", artefacts=REALISTIC, seed=1, **simulate_keys) -> Simulation:
    """A :class:`Simulation` of the paper's set-up; ``simulate_keys`` go to ``[simulate]`` (or ``changes=``)."""
    sim = Simulation.from_dict(scene_tables(kind, artefacts, **simulate_keys), source="scene.toml")
    return dataclasses.replace(sim, seed=seed)


def make_run(folder, kind="rigid", artefacts=REALISTIC, seed=1, **simulate_keys):
    """Simulate a run into ``folder``; return ``(folder, truth)``."""
    sim = make_simulation(kind, artefacts, seed, **simulate_keys)
    return folder, simulate(sim, folder)


def write_hand_logs(folder, *, rate=2e-4, duplicate=()):
    """Logs of two 40 s steps (20 and 40 mbar, ESI dialect) and a Kern balance collecting ``rate`` kg/s
    exactly, written into the new folder ``folder``; the balance lines at indices ``duplicate`` are
    logged twice."""
    import numpy as np
    import pandas as pd

    folder.mkdir(parents=True)
    t = np.arange(800) / 10.0
    target = np.where(t < 40, 20.0, 40.0)
    lines = ["Time [s]\tP(Target)[mbar]\tP(Read)[mbar]\t"] + [f"{a:.4f}\t{b:.4f}\t{b:.4f}\t" for a, b in zip(t, target)]
    (folder / "pressure.txt").write_text("\r\n".join(lines) + "\r\n", encoding="latin-1")
    stamps = pd.Timestamp("2025-03-14 10:00:00") + pd.to_timedelta(t, unit="s")
    bal = [f"{s.isoformat(sep=' ', timespec='milliseconds')}     + {rate * x * 1e3:9.4f} g" for s, x in zip(stamps, t)]
    for i in sorted(duplicate, reverse=True):
        bal.insert(i + 1, bal[i])
    (folder / "balance.txt").write_text("\n".join(bal) + "\n")
    return folder


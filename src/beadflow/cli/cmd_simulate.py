"""``beadflow simulate``: a synthetic run folder with known truth."""
from __future__ import annotations

import dataclasses
import shlex
import sys
from pathlib import Path

from beadflow.cli import Argument, Option, command, echo

HELP = (
    "Write a synthetic run folder (run.toml, pressure.txt, balance log, truth.json) from a scene file.\n\n"
    "The scene file holds run.toml's tables plus [simulate] (true Phi and E_s, the pressure protocol, the "
    "instruments) and [simulate.artefacts] (settling, drops, unstable, resolution, noise, emptying, "
    "controller_noise, overshoot, clock_offset, jitter; each off unless given). The steady flow of each step "
    "comes from the model (beadflow.solve) at the true inlet pressure. Options override the file.\n\n"
    "Example: beadflow simulate scene.toml --out data/raw/synthetic/run-1 --seed 3"
)


@command("simulate", help=HELP, no_args_is_help=True)
def simulate_cmd(
    scene: Path = Argument(..., help="Scene file: run.toml tables plus a [simulate] table."),
    out: Path = Option(..., "--out", "-o", help="Run folder to write (new, empty, or an earlier simulated run)."),
    seed: int = Option(None, "--seed", help="Seed of the random streams (default: [simulate] seed)."),
    Phi: float = Option(None, "--Phi", help="True reference porosity."),
    E_s: str = Option(None, "--E-s", help="True skeleton Young's modulus, e.g. '2.5e4 Pa'."),
    pressures: str = Option(None, "--pressures", help="Set pressures, comma-separated, e.g. '20 mbar, 50 mbar'."),
    hold: str = Option(None, "--hold", help="Hold time of each step, e.g. '30 s'."),
    balance_dialect: str = Option(None, "--balance-dialect", help="Balance log to write: kern, sics or csv."),
    ideal: bool = Option(False, "--ideal", help="Switch every artefact off (ideal logs)."),
    transient: str = Option(None, "--transient", help="Relaxation after each step from the time-dependent "
                            "model: on, off (first-order relaxation) or auto (default: [simulate] transient, off)."),
):
    from beadflow.errors import InputError
    from beadflow.lab.readers.balance import DIALECTS
    from beadflow.lab.simulate import Artefacts, Simulation, simulate
    from beadflow.units import to_si

    sim = Simulation.load(scene)
    changes = {}
    if seed is not None:
        if seed < 0:
            raise InputError("--seed must be a non-negative integer")
        changes["seed"] = seed
    if Phi is not None:
        if not 0 < Phi < 1:
            raise InputError(f"--Phi {Phi:g}: need 0 < Phi < 1")
        changes["Phi"] = Phi
    if E_s is not None:
        changes["E_s"] = to_si(E_s, "[pressure]", key="--E-s")
    if pressures is not None:
        changes["pressures"] = tuple(to_si(p, "[pressure]", key="--pressures") for p in pressures.split(",") if p.strip())
    if hold is not None:
        changes["hold"] = to_si(hold, "[time]", key="--hold")
    if balance_dialect is not None:
        if balance_dialect not in DIALECTS:
            raise InputError(f"--balance-dialect {balance_dialect!r}; allowed: {', '.join(DIALECTS)}")
        changes["balance_dialect"] = balance_dialect
    if ideal:
        changes["artefacts"] = Artefacts()
    if transient is not None:
        if transient not in ("auto", "on", "off"):
            raise InputError(f"--transient {transient!r}; allowed: auto, on, off")
        changes["transient"] = transient
    sim = dataclasses.replace(sim, **changes)
    command_line = "beadflow " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else None
    from beadflow.cli.cmd_fit import live_bar

    with live_bar(f"simulating {len(sim.pressures)} steps", "steps"):  # no inner progress: a running bar with the time
        truth = simulate(sim, out, command=command_line)
    steps = truth["steps"]
    used = [e for e in truth["effects"]["effects"] if e["effect"] == "transient" and e["used"]]
    echo(f"{out}: {len(steps)} steps, artefacts: {', '.join(truth['artefacts_on']) or 'none'}"
         + ("; relaxation: time-dependent model" if used and sim.artefacts.settling else ""))

import pytest

from tests.lab.samples import REALISTIC, make_run

FLEXIBLE = {**REALISTIC, "drops": "80 mg", "unstable": "0.03 s", "emptying": "60 g", "clock_offset": "-1.8 s"}

#: Realistic generated runs: (kind, artefacts, seed, balance dialect).
RUNS = {
    "rigid-kern": ("rigid", REALISTIC, 1, "kern"),
    "rigid-csv": ("rigid", REALISTIC, 7, "csv"),
    "rigid-sics": ("rigid", REALISTIC, 11, "sics"),
    "flexible-sics": ("flexible", FLEXIBLE, 2, "sics"),
    "flexible-kern": ("flexible", FLEXIBLE, 5, "kern"),
}


@pytest.fixture(scope="session")
def generated(tmp_path_factory):
    """Make (once per session) and return ``name -> (run folder, truth)`` for :data:`RUNS`."""
    made = {}

    def get(name):
        if name not in made:
            kind, artefacts, seed, dialect = RUNS[name]
            folder = tmp_path_factory.mktemp("runs") / name
            made[name] = make_run(folder, kind, artefacts, seed, balance_dialect=dialect)
        return made[name]

    return get


@pytest.fixture(scope="session")
def ideal_run(tmp_path_factory):
    """A rigid run with every artefact off."""
    return make_run(tmp_path_factory.mktemp("runs") / "ideal", "rigid", {}, 3)

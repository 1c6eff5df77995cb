"""Start-up of the command line: CPU time of whole processes (user + system, from the kernel's accounting of
each child), medians of 5 runs, the commands alternated within each round so that a change in the machine's
load falls on all of them alike.

    python benchmarks/bench_cli.py                 # solve --P 890 --S 1e4 against `python -c "import numpy"`
    python benchmarks/bench_cli.py --table         # also every command's --help, --version (docs/cli.md)
    python benchmarks/bench_cli.py --imports       # CPU cost of each module beadflow solve imports
    python benchmarks/bench_cli.py --octave DIR    # also the authors' solver in octave-cli (DIR: their Solvers/)

The target (issue 19): ``beadflow solve --P 890 --S 1e4`` within 1.5x of ``import numpy``. The authors' code
(https://github.com/RichMcn/Compaction, not part of beadflow) is timed when ``octave-cli`` is on the PATH and
``--octave`` (or ``BEADFLOW_COMPACTION``) names the folder holding ``SolveUntilTol.m``.
"""
from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
#: as installed: bytecode cached (an environment that forbids writing it would time the compiler instead)
ENV = {**{k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"},
       "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}
PY = sys.executable
BEADFLOW = [PY, "-m", "beadflow"]
POINT = ["solve", "--P", "890", "--S", "1e4"]
#: SolveUntilTol(Pcal, Lcal, Scal, Tcal, Phi, tol, Apr): the same point, their tolerance 1e-4, the paper's
#: approximate membrane profile (Apr = 1), which is beadflow's membrane wall
OCTAVE_CALL = "SolveUntilTol(890, 0, 1e4, 1e-4, 0.05, 1e-4, 1);"


def cpu_seconds(cmd: list[str]) -> float:
    """CPU time (user + system) of one run of ``cmd`` and its children."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def medians(cmds: dict[str, list[str]], repeats: int = 5) -> dict[str, float]:
    """Median CPU seconds of each command over ``repeats`` rounds, alternated within each round (after one
    untimed warm-up round: bytecode caches, the page cache)."""
    for cmd in cmds.values():
        cpu_seconds(cmd)
    times = {name: [] for name in cmds}
    for _ in range(repeats):
        for name, cmd in cmds.items():
            times[name].append(cpu_seconds(cmd))
    return {name: statistics.median(t) for name, t in times.items()}


def commands() -> list[str]:
    """Every command of ``beadflow --help``."""
    sys.path.insert(0, str(SRC))
    from beadflow.cli import app

    return app.list_commands(None)


def octave_command(folder: str | None) -> list[str] | None:
    """The octave-cli call of the authors' solver, or None without octave-cli or their code."""
    folder = folder or os.environ.get("BEADFLOW_COMPACTION")
    if not folder or shutil.which("octave-cli") is None or not (Path(folder) / "SolveUntilTol.m").is_file():
        return None
    return ["octave-cli", "--no-init-file", "-q", "--eval", f"addpath('{Path(folder).resolve()}'); {OCTAVE_CALL}"]


IMPORT_PROBE = r"""
import sys, time, importlib
out = []
for name in sys.argv[1:]:
    t = time.process_time()
    try:
        importlib.import_module(name)
    except ImportError:  # optional (a compiled kernel not built)
        continue
    out.append((name, time.process_time() - t))
for name, dt in out:
    print(f"{name}\t{dt * 1e3:.1f}")
"""


def import_costs(repeats: int = 5) -> list[tuple[str, float]]:
    """Median CPU ms each module adds to ``beadflow solve``'s imports, imported one by one in the order
    ``-X importtime`` shows (so each row is what that module itself costs beyond those before it)."""
    proc = subprocess.run([*BEADFLOW[:1], "-X", "importtime", "-m", "beadflow", *POINT], env=ENV,
                          capture_output=True, text=True, check=True)
    order = []
    for line in proc.stderr.splitlines():
        name = line.rsplit("|", 1)[-1].strip()
        top = name.split(".")[0]
        if top in ("numpy", "scipy", "click", "beadflow") and name.count(".") <= (2 if top == "beadflow" else 0):
            if name not in order:
                order.append(name)
    runs = []
    for _ in range(repeats):
        res = subprocess.run([PY, "-c", IMPORT_PROBE, *order], env=ENV, capture_output=True, text=True, check=True)
        runs.append(dict((n, float(v)) for n, v in (row.split("\t") for row in res.stdout.splitlines())))
    return [(name, statistics.median(r[name] for r in runs)) for name in order if name in runs[0]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--table", action="store_true", help="also every command's --help and --version")
    ap.add_argument("--imports", action="store_true", help="CPU cost of each module beadflow solve imports")
    ap.add_argument("--octave", metavar="DIR", help="folder with the authors' SolveUntilTol.m")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    cmds = {'python -c "import numpy"': [PY, "-c", "import numpy"], "beadflow " + " ".join(POINT): BEADFLOW + POINT}
    octave = octave_command(args.octave)
    if octave is not None:
        cmds["octave-cli " + OCTAVE_CALL] = octave
    if args.table:
        cmds["python -c pass"] = [PY, "-c", "pass"]
        cmds["beadflow --version"] = BEADFLOW + ["--version"]
        cmds["beadflow --help"] = BEADFLOW + ["--help"]
        cmds.update({f"beadflow {c} --help": BEADFLOW + [c, "--help"] for c in commands()})
    got = medians(cmds, args.repeats)
    numpy_s = got['python -c "import numpy"']
    print(f"\n| command | CPU s (median of {args.repeats}) | x import numpy |\n|---|---:|---:|")
    for name, s in got.items():
        print(f"| `{name}` | {s:.3f} | {s / numpy_s:.2f} |")
    if octave is None:
        print("\n(octave-cli or the authors' code not found: pass --octave DIR to compare)")
    if args.imports:
        print("\n| module (in import order) | CPU ms it adds (median) |\n|---|---:|")
        for name, ms in import_costs(args.repeats):
            print(f"| `{name}` | {ms:.1f} |")


if __name__ == "__main__":
    main()

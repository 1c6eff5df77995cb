"""Regenerate tests/data/regime_labels_PS100.npz, the reference of tests/test_map_labels.py (a regression check).

Run from the repository root with the source tree on the path:
``PYTHONPATH=src python tests/data/make_regime_labels.py``. It overwrites the reference only when given
``--write`` (the labels are the regression baseline; regenerate them only on purpose, and say why in the
commit); without it, it prints how the map of this tree differs from the stored reference.
"""
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from beadflow.maps import compute_map

OUT = Path(__file__).parent / "regime_labels_PS100.npz"
NAMES = ["darcy", "sub-darcy", "plateau", "super-darcy", "no-steady-state", "not-converged"]


def main(write: bool) -> None:
    t = time.perf_counter()
    m = compute_map("P-S", L=0.0, T=1e-4, Phi=0.05, resolution=100, executor="process", workers=2)
    print(f"elapsed {time.perf_counter() - t:.1f} s; {m.counts()}")
    cls = m.classes()
    code = np.zeros(cls.shape, dtype=np.int8)
    for i, name in enumerate(NAMES):
        code[cls == name] = i
    if not write:
        ref = np.load(OUT)
        print(f"cells differing from the reference ({ref['commit']}): {int(np.sum(ref['labels'] != code))}")
        return
    commit = subprocess.check_output(["git", "rev-parse", "HEAD"]).decode().strip()
    np.savez_compressed(OUT, labels=code, names=np.array(NAMES), P=m.load, S=m.S, T=1e-4, Phi=0.05, L=0.0,
                        rtol=m.settings["rtol"], max_nodes=m.settings["max_nodes"], commit=np.array(commit))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main("--write" in sys.argv[1:])

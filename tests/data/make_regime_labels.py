import time, numpy as np, subprocess
from beadflow.regime_map import compute_map
t=time.perf_counter()
m = compute_map("P-S", L=0.0, T=1e-4, Phi=0.05, resolution=100, executor="process", workers=2)
print("elapsed", time.perf_counter()-t)
cls = m.classes()
names = ["darcy","sub-darcy","plateau","super-darcy","no-steady-state","not-converged"]
code = np.zeros(cls.shape, dtype=np.int8)
for i,n in enumerate(names): code[cls==n]=i
commit = subprocess.check_output(["git","rev-parse","HEAD"]).decode().strip()
np.savez_compressed("tests/data/regime_labels_PS100.npz", labels=code, names=np.array(names), P=m.load, S=m.S,
    T=1e-4, Phi=0.05, L=0.0, rtol=m.settings["rtol"], max_nodes=m.settings["max_nodes"], commit=np.array(commit))
print(m.counts())

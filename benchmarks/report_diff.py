"""Compare two ``report.json`` files, volatile keys left out: every leaf that differs, grouped by section.

    .venv/bin/python benchmarks/report_diff.py A/report.json B/report.json [--rtol 1e-12]

The volatile keys are the ones ``A`` lists under ``volatile_keys`` (timestamps, timings, the git state).
Numbers count as equal within ``--rtol`` (relative; default 0: bit for bit). Printed: the number of differing
leaves, then per section (the first three levels of the path) how many, the largest relative change and
one example. Exit code 0 either way (this reports; it does not judge).
"""
from __future__ import annotations

import argparse
import json
import math


def differences(a, b, volatile, rtol: float = 0.0, path: str = "") -> list:
    """``(path, what, relative change or None)`` of every leaf of ``a`` and ``b`` that differs."""
    out = []
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in volatile:
                continue
            if k not in a or k not in b:
                out.append((f"{path}/{k}", "only in " + ("B" if k not in a else "A"), None))
            else:
                out += differences(a[k], b[k], volatile, rtol, f"{path}/{k}")
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [(path, f"length {len(a)} against {len(b)}", None)]
        for i, (x, y) in enumerate(zip(a, b)):
            out += differences(x, y, volatile, rtol, f"{path}[{i}]")
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        if a != b and not (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)):
            rel = abs(a - b) / max(abs(a), abs(b), 1e-300)
            if rel > rtol:
                out.append((path, f"{a!r} -> {b!r}", rel))
    elif a != b:
        out.append((path, f"{str(a)[:80]!r} -> {str(b)[:80]!r}", None))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--rtol", type=float, default=0.0)
    args = ap.parse_args()
    with open(args.a, encoding="utf-8") as fa, open(args.b, encoding="utf-8") as fb:
        a, b = json.load(fa), json.load(fb)
    volatile = set(a.get("volatile_keys", [])) | {"volatile_keys"}
    diffs = differences(a, b, volatile, args.rtol)
    print(f"{len(diffs)} differing leaves (volatile keys {sorted(volatile - {'volatile_keys'})} left out, rtol {args.rtol:g})")
    groups = {}
    for path, what, rel in diffs:
        key = "/".join(part.split("[")[0] for part in path.split("/")[:4])
        g = groups.setdefault(key, {"n": 0, "rel": 0.0, "example": (path, what)})
        g["n"] += 1
        g["rel"] = max(g["rel"], rel or 0.0)
    for key, g in groups.items():
        print(f"  {key}: {g['n']} leaves, largest relative change {g['rel']:.2e}; e.g. {g['example'][0]}: {g['example'][1]}")


if __name__ == "__main__":
    main()

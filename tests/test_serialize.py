"""The one JSON encoder: NaN and infinity to None, numpy to plain, no negative zero; results round-trip."""
import json
from pathlib import Path

import numpy as np

from beadflow.model.result import SteadyResult
from beadflow.model.solve import solve
from beadflow.serialize import jsonable


def test_values_become_plain_json():
    got = jsonable({"a": np.array([[1.5, np.nan], [np.inf, -0.0]]), 2: (np.int64(3), np.bool_(True)),
                    "p": Path("x/y"), "s": np.array(["u", "v"], dtype=object), "z": np.float64(-0.0),
                    "n": np.array(np.nan)})
    assert got == {"a": [[1.5, None], [None, 0.0]], "2": [3, True], "p": "x/y", "s": ["u", "v"], "z": 0.0,
                   "n": None}
    text = json.dumps(got, allow_nan=False)
    assert "-0" not in text and "NaN" not in text


def test_a_batch_with_a_failed_point_round_trips_through_json():
    r = solve(np.array([1.0, 100.0]), S=100.0, T=1e-4, Phi=0.05, errors="flag", profiles=True)
    assert r.status[1] == "no-steady-state" and np.isnan(r.Q[1])
    d = json.loads(json.dumps(r.to_dict(profiles=True), allow_nan=False))
    back = SteadyResult.from_dict(d)
    assert back.Q[0] == r.Q[0] and np.isnan(back.Q[1])
    assert np.array_equal(np.asarray(back.profiles["phi"]), np.asarray(r.profiles["phi"]), equal_nan=True)


def test_csv_text_is_pandas_to_csv_byte_for_byte():
    import pandas as pd

    from beadflow.serialize import csv_text

    rng = np.random.default_rng(3)
    n = 500
    x = rng.standard_normal(n) * 10.0 ** rng.uniform(-300, 300, n)
    x[::17] = np.nan
    x[5], x[6], x[7] = np.inf, -np.inf, -0.0
    frame = pd.DataFrame({"P": 10.0 ** rng.uniform(-9, 9, n), "x": x, "k": np.arange(n) - 250,
                          "ok": rng.random(n) < 0.5, "regime": rng.choice(["darcy", "plateau", "no-steady-state"], n)})
    for f in (frame, frame.iloc[:0], frame.assign(regime=frame["regime"].where(rng.random(n) < 0.9)),
              frame.assign(regime="a, b"), frame.rename(columns={"x": 'x "quoted"'})):
        assert csv_text(f) == f.to_csv(index=False, float_format="%.12g")
    assert csv_text(frame, "%.6e") == frame.to_csv(index=False, float_format="%.6e")
    # the same tables as dicts of arrays (text as str or object arrays): the bytes of pandas.DataFrame(d)
    as_dict = {c: frame[c].to_numpy() for c in frame.columns}
    text_dict = {**as_dict, "regime": as_dict["regime"].astype(str)}
    missing = {**as_dict, "regime": np.where(rng.random(n) < 0.9, as_dict["regime"], None)}
    for d in (as_dict, text_dict, missing, {**as_dict, "regime": np.full(n, "a, b")}, {c: v[:0] for c, v in as_dict.items()}):
        assert csv_text(d) == pd.DataFrame(d).to_csv(index=False, float_format="%.12g")


def test_a_map_table_is_written_without_pandas(tmp_path):
    """write_table of a map: the bytes of the DataFrame's CSV, and pandas is not imported for it."""
    import subprocess
    import sys

    code = ("import sys; from beadflow.maps import compute_map, write_table;"
            "m = compute_map('P-S', resolution=(4, 3), executor='serial', workers=1);"
            f"write_table(m, {str(tmp_path / 'map.csv')!r}); print('pandas' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr
    from beadflow.maps import compute_map, read_table

    m = compute_map("P-S", resolution=(4, 3), executor="serial", workers=1)
    body = "".join(line for line in (tmp_path / "map.csv").read_text().splitlines(keepends=True) if not line.startswith("# "))
    assert body == m.frame().to_csv(index=False, float_format="%.12g")
    df, _ = read_table(tmp_path / "map.csv")
    assert len(df) == 12

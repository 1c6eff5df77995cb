"""Files and tables of steady results (the model writes none itself)."""
import json

import numpy as np
import pytest

import beadflow
from beadflow import results_io
from beadflow.errors import InputError


def test_result_round_trips_through_npz(tmp_path):
    r = beadflow.solve(np.array([1.0, 890.0]), S=1e4)
    path = results_io.save_result(r, tmp_path / "r.npz")
    back = results_io.load_result(path)
    np.testing.assert_array_equal(back.Q, r.Q)
    assert list(back.regime) == list(r.regime) and back.effects == r.effects
    assert back.nodes.dtype.kind == "i" and back.compacted.dtype == bool
    np.testing.assert_array_equal(back.profiles["phi"], r.profiles["phi"])
    scalar = results_io.load_result(results_io.save_result(r[1], tmp_path / "one.npz"))
    assert scalar.Q == r.Q[1] and isinstance(scalar.regime, str)


def test_json_and_tables(tmp_path):
    r = beadflow.solve(np.array([1.0, 890.0]), S=1e4)
    d = json.loads((results_io.save_json(r, tmp_path / "r.json")).read_text())
    assert d["Q"] == list(r.Q)
    assert results_io.to_table(r).shape[0] == 2
    frame = results_io.profile_table(r[1])
    assert list(frame.columns) == ["z", "phi", "chi", "p", "D_z", "u_z", "eps_zz"]
    with pytest.raises(TypeError):
        results_io.profile_table(r)


def test_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        results_io.load_result(tmp_path / "nope.npz")


def test_model_result_writes_no_files_and_needs_no_pandas():
    import beadflow.model.result as res

    src = open(res.__file__, encoding="utf-8").read()
    assert "fileio" not in src and "import pandas" not in src
    assert not hasattr(res.SteadyResult, "save")


# --- Parquet (the `parquet` extra) -------------------------------------------------------------------

def test_every_table_of_a_stage_output_round_trips_through_parquet(tmp_path):
    pytest.importorskip("pyarrow", reason="Parquet is the optional `parquet` extra (pyarrow)")
    import pandas as pd

    folder = tmp_path / "stage"
    folder.mkdir()
    steps = pd.DataFrame({"step": [1, 2], "p_inlet_Pa": [3464.0, 4004.5], "steady": [True, False],
                          "flags": ["", "too-short"], "q_m3_per_s": [1.7e-7, float("nan")]})
    steps.to_csv(folder / "steps.csv", index=False)
    (folder / "sub").mkdir()
    (folder / "sub" / "map.csv").write_text('# plane: "P-S"\n# resolution: 2\nP,S,regime\n1.0,2.0,darcy\n3.0,4.0,\n')
    written = results_io.tables_to_parquet(folder, tmp_path / "pq")
    assert sorted(p.relative_to(tmp_path / "pq").as_posix() for p in written) == ["steps.parquet", "sub/map.parquet"]
    back, meta = results_io.read_parquet(tmp_path / "pq" / "steps.parquet")
    pd.testing.assert_frame_equal(back, pd.read_csv(folder / "steps.csv"))
    assert meta == {}
    m, meta = results_io.read_parquet(tmp_path / "pq" / "sub" / "map.parquet")
    assert meta == {"plane": "P-S", "resolution": 2} and list(m["S"]) == [2.0, 4.0] and m["regime"].isna().tolist() == [False, True]
    # the same table gives the same bytes (a rerun does not make a stage stale)
    again = results_io.tables_to_parquet(folder, tmp_path / "pq2")
    assert [p.read_bytes() for p in again] == [p.read_bytes() for p in written]


def test_parquet_without_pyarrow_names_the_extra(tmp_path, monkeypatch):
    import builtins

    real = builtins.__import__

    def no_pyarrow(name, *a, **k):
        if name.startswith("pyarrow"):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    with pytest.raises(InputError, match=r'pip install -e "\.\[parquet\]"'):
        results_io.write_parquet(None, tmp_path / "x.parquet")

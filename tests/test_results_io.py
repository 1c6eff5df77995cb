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

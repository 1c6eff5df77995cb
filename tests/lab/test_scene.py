import datetime as dt
import math

import numpy as np
import pytest

import beadflow
from beadflow.errors import InputError
from beadflow.lab.fluid import water_density, water_viscosity
from beadflow.lab.scene import Scene
from beadflow.model.asymptotics import Q_rigid
from tests.lab.samples import tables, toml_text


def scene(wall="rigid", **changes):
    return Scene.from_dict(tables(wall, **changes), source="run.toml")


def test_values_are_si_floats():
    s = scene("flexible")
    assert (s.l0, s.r0, s.r_b) == pytest.approx((0.091, 0.010, 0.00075))
    assert (s.E_b, s.t_w, s.nu_b) == pytest.approx((2.1e6, 1e-3, 0.5))
    assert s.reservoir_diameter == pytest.approx(0.1) and s.level0 == pytest.approx(0.15)
    assert s.temperature == pytest.approx(294.15) and s.settle == 10.0
    assert s.pressure_start == dt.datetime(2025, 3, 14, 10, 0, 0)


def test_fluid_defaults_to_water_at_the_temperature_and_can_be_given():
    s = scene()
    assert s.rho == pytest.approx(water_density(294.15)) and s.mu == pytest.approx(water_viscosity(294.15))
    s = scene(**{"fluid.density": "1.01 g/cm^3", "fluid.viscosity": "1.2 cP"})
    assert (s.rho, s.mu) == pytest.approx((1010.0, 1.2e-3))


def test_groups_by_hand_for_the_paper_set_up():
    s = scene("flexible")
    E_s = 2.5e4
    eps = 0.010 / 0.091
    assert s.L(E_s) == pytest.approx(s.rho * 9.80665 * 0.091 / E_s)
    assert s.S(E_s) == pytest.approx(2.1e6 * 1e-3 / (E_s * 0.010))  # 8.4
    assert s.T() == pytest.approx(eps**4 * 0.1**2 / (12 * 0.75))
    assert s.P(np.array([2500.0, 5e4]), E_s) == pytest.approx([0.1, 2.0])
    assert s.k_bar == pytest.approx(0.00075**2 / 150)
    g = s.groups(E_s, 5e4)
    assert set(g) == {"P", "L", "S", "T"} and g["S"] == pytest.approx(8.4)


def test_kozeny_carman_constant_is_configurable():
    assert scene(**{"bed.kozeny_carman": 180}).k_bar == pytest.approx(0.00075**2 / 180)


def test_flow_scale_and_both_conversions():
    s = scene()
    E_s = np.array([1e4, 2.5e4])
    scale = s.k_bar * E_s * 0.010**2 / (s.mu * 0.091)
    assert s.flow_scale(E_s) == pytest.approx(scale)
    assert s.dimensional_flow(0.003, E_s) == pytest.approx(0.003 * scale)
    q = np.array([1e-7, 3e-7])
    assert s.dimensional_flow(s.dimensionless_flow(q, 2.5e4), 2.5e4) == pytest.approx(q, rel=1e-14)


def test_model_inputs_feed_the_solver():
    s = scene()
    r = beadflow.solve(**s.model_inputs(2.5e4, 3e4), Phi=0.15)
    assert r.Q == pytest.approx(Q_rigid(3e4 / 2.5e4, s.L(2.5e4), 0.15), rel=1e-10)
    f = scene("flexible")
    inputs = f.model_inputs(2.5e4, 3e4)
    assert inputs["wall"] == "membrane" and inputs["S"] == pytest.approx(8.4)


def test_rigid_run_needs_no_wall_but_a_flexible_one_does_when_groups_are_asked_for():
    rigid = scene()
    assert "S" not in rigid.groups(2.5e4) and not rigid.has_wall_properties
    with pytest.raises(InputError, match="key 'wall'"):
        rigid.S(2.5e4)
    flexible = Scene.from_dict(tables("flexible", wall=None), source="run.toml")
    with pytest.raises(InputError, match=r"run.toml, key 'wall'.*\[wall\]"):
        flexible.groups(2.5e4)


@pytest.mark.parametrize("key, value, message", [
    ("bed.height", "91", "no unit"),
    ("bed.height", 91, "no unit"),
    ("bed.height", "91 furlongz", "unknown unit"),
    ("bed.height", "91 kPa", "expected a length"),
    ("fluid.temperature", "hot", "cannot read|unknown unit"),
    ("reservoir.refilled", "no", "true or false"),
    ("run.wall", "glass", "allowed: rigid, flexible"),
    ("clock.pressure_start", "yesterday", "ISO 8601"),
    ("bed.bead_diameter", "25 mm", "not smaller"),
    ("bed.height", "-91 mm", "positive"),
])
def test_bad_values_name_the_file_and_key(key, value, message):
    with pytest.raises(InputError, match=rf"run.toml, key '{key}': .*({message})"):
        scene(**{key: value})


@pytest.mark.parametrize("key", ["run.id", "bed.height", "files.balance", "reservoir.refilled",
                                 "fluid.temperature", "clock.pressure_start", "pressure.read_column"])
def test_missing_keys_name_the_key(key):
    with pytest.raises(InputError, match=rf"key '{key}': missing required key"):
        scene(**{key: None})


def test_missing_table_and_unknown_key_with_a_suggestion():
    with pytest.raises(InputError, match=r"key 'bed': missing table \[bed\]"):
        scene(bed=None)
    with pytest.raises(InputError, match="key 'bed.heigth': unknown key; did you mean 'height'"):
        scene(**{"bed.heigth": "91 mm"})


def test_unknown_tables_are_kept_aside():
    assert scene(notes_table={"x": 1}).extra_tables == ("notes_table",)


def test_load_reads_a_folder_or_a_file_and_reports_toml_errors(tmp_path):
    (tmp_path / "run.toml").write_text(toml_text(tables()))
    assert Scene.load(tmp_path).run_id == "rigid-test"
    assert Scene.load(tmp_path / "run.toml").run_dir == tmp_path
    bad = tmp_path / "bad.toml"
    bad.write_text("[bed\nheight = 1")
    with pytest.raises(InputError, match="bad.toml:1: malformed TOML"):
        Scene.load(bad)
    with pytest.raises(InputError, match="no such file or folder"):
        Scene.load(tmp_path / "missing")


def test_toml_datetimes_and_dates_are_accepted():
    s = scene(**{"clock.pressure_start": dt.datetime(2025, 3, 14, 9, 30), "run.date": dt.date(2025, 3, 14)})
    assert s.pressure_start.hour == 9 and s.date == "2025-03-14"


def test_e_s_must_be_positive():
    with pytest.raises(InputError, match="E_s"):
        scene().L(0.0)
    assert math.isfinite(scene().L(np.array([1e4, 1e5]))[0])


# ------------------------------------------------------------------------------------------ issue 10
@pytest.mark.parametrize("key", ["files.pressure", "files.balance"])
@pytest.mark.parametrize("value", ["../../../../etc/passwd", "/etc/passwd", "sub/../../outside.txt", ""])
def test_files_must_lie_inside_the_run_folder(tmp_path, key, value):
    (tmp_path / "run.toml").write_text(toml_text(tables(**{key: value})))
    with pytest.raises(InputError, match=rf"run.toml(:\d+)?, key '{key}': .*inside the run folder"):
        Scene.load(tmp_path)


def test_files_in_a_subfolder_of_the_run_are_fine(tmp_path):
    (tmp_path / "run.toml").write_text(toml_text(tables(**{"files.pressure": "logs/./pressure.txt"})))
    assert Scene.load(tmp_path).pressure_path == tmp_path / "logs" / "pressure.txt"


@pytest.mark.parametrize("run_id", ["run\x1b[31m", "a\nb", "tab\there", "nul\x00", "del\x7f", "c1\x85"])
def test_control_characters_in_a_run_id_are_refused(run_id):
    with pytest.raises(InputError, match=r"key 'run.id': .*control character"):
        scene(**{"run.id": run_id})


@pytest.mark.parametrize("run_id", ["<script>alert(1)</script>", "A & B", "Lauf 3 – Stufe ü", "with spaces"])
def test_other_run_ids_are_kept_as_data(run_id):
    assert scene(**{"run.id": run_id}).run_id == run_id


def test_reader_errors_carry_the_line_of_the_key(tmp_path):
    (tmp_path / "run.toml").write_text(toml_text(tables(**{"bed.height": "91 mmm"})))
    text = (tmp_path / "run.toml").read_text().splitlines()
    line = next(i for i, s in enumerate(text, start=1) if s.startswith("height"))
    with pytest.raises(InputError, match=rf"run.toml:{line}, key 'bed.height': unknown unit"):
        Scene.load(tmp_path)

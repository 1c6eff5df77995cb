import pytest

from beadflow.errors import InputError
from beadflow.lab.readers import read_balance, read_pressure
from beadflow.lab.readers.base import match_column, parse_stamps, read_text
from beadflow.lab.scene import Scene
from tests.lab.samples import tables


def test_read_text_prefers_utf8_then_latin1(tmp_path):
    (tmp_path / "a").write_bytes("µ".encode("utf-8"))
    (tmp_path / "b").write_bytes(b"\xb5")
    assert read_text(tmp_path / "a") == ("µ", "utf-8")
    assert read_text(tmp_path / "b") == ("µ", "latin-1")
    (tmp_path / "c").write_bytes(b"\x00\x01\x02")
    with pytest.raises(InputError, match="binary"):
        read_text(tmp_path / "c")
    with pytest.raises(InputError, match="is a folder"):
        read_text(tmp_path)


def test_match_column_substring_glob_and_errors():
    names = ["Time [s]", "Kenobi Ch.  1(Read)[mbar]", "Kenobi Ch.  2(Read)[mbar]"]
    assert match_column(names, "ch. 2", what="x", path="f") == names[2]
    assert match_column(names, "Kenobi*1(Read)*", what="x", path="f") == names[1]
    with pytest.raises(InputError, match="matches several"):
        match_column(names, "Kenobi", what="x", path="f")


def test_stamps_in_seconds_after_midnight_of_the_first_day():
    secs, origin = parse_stamps(["2025-03-14T23:59:59.5", "2025-03-15 00:00:00,5"], [1, 2], "f")
    assert origin.day == 14 and secs[1] - secs[0] == pytest.approx(1.0) and secs[0] == pytest.approx(86399.5)


def test_dialects_from_run_toml_override_detection(tmp_path):
    (tmp_path / "pressure.txt").write_bytes(b"Time [s]\tP(Read)[mbar]\t\n0\t1\t\n")
    (tmp_path / "balance.txt").write_text("0.0 S S 1.0 g\n0.5 S S 1.1 g\n")
    t = tables(**{"pressure.read_column": "P(Read)"})
    scene = Scene.from_dict(t, source=tmp_path / "run.toml")
    assert read_balance(scene).dialect == "sics"
    forced = Scene.from_dict(tables(**{"pressure.read_column": "P(Read)", "dialect.balance": "kern"}),
                             source=tmp_path / "run.toml")
    with pytest.raises(InputError, match="not a kern reading"):
        read_balance(forced)
    assert read_pressure(scene).read[0] == pytest.approx(100.0)
    wrong = Scene.from_dict(tables(**{"pressure.read_column": "P(Read)", "dialect.pressure": "labview"}),
                            source=tmp_path / "run.toml")
    with pytest.raises(InputError, match="unknown pressure dialect 'labview'; allowed: esi"):
        read_pressure(wrong)

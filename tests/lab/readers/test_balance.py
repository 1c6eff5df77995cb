import datetime as dt

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from beadflow.errors import InputError
from beadflow.lab.readers.balance import detect, read_balance
from beadflow.lab.readers.base import ERROR, OVERLOAD, STABLE, UNDERLOAD, UNSTABLE, BUSY

# Kern classic print lines as a PC logger writes them: stamp, then the 18-character reading; the
# unit is missing while the reading is unstable; the beaker is lifted (pan reads minus the beaker),
# put back empty, and the flow carries on.
KERN = """\
2025-03-14 10:02:11.250     +  12.345 g
2025-03-14 10:02:11.350     +  12.351
2025-03-14 10:02:11.450     +  12.360 g
2025-03-14 10:02:11.550       =Overload=
2025-03-14 10:02:11.650        Error
2025-03-14 10:02:11.750     -  45.002 g
2025-03-14 10:02:11.850     -  45.001 g
2025-03-14 10:02:11.950     +   0.102
2025-03-14 10:02:12.050     +   0.310 g
2025-03-14 10:02:12.150     +   0.000321 kg
"""
SICS = """\
2025-03-14 10:02:11.250 S S      12.345 g
2025-03-14 10:02:11.350 S D      12.350 g
2025-03-14 10:02:11.450 S I
2025-03-14 10:02:11.550 S +
2025-03-14 10:02:11.650 S -
2025-03-14 10:02:11.750 ES
2025-03-14 10:02:11.850 S S      -0.012 g
"""


def write(tmp_path, text, name="balance.txt", eol="\n"):
    path = tmp_path / name
    path.write_bytes(text.replace("\n", eol).encode("latin-1"))
    return path


@pytest.mark.parametrize("eol", ["\n", "\r\n"])
def test_kern_lines(tmp_path, eol):
    log = read_balance(write(tmp_path, KERN, eol=eol))
    assert log.dialect == "kern"
    assert list(log.status) == [STABLE, UNSTABLE, STABLE, OVERLOAD, ERROR, STABLE, STABLE, UNSTABLE, STABLE, STABLE]
    expected = [12.345, 12.351, 12.360, np.nan, np.nan, -45.002, -45.001, 0.102, 0.310, 0.321]
    assert log.mass * 1e3 == pytest.approx(expected, nan_ok=True, abs=1e-12)
    assert log.origin == dt.datetime(2025, 3, 14)
    assert log.time[0] == pytest.approx(10 * 3600 + 2 * 60 + 11.25)
    assert np.diff(log.time) == pytest.approx(np.full(9, 0.1))
    assert log.counts() == {"stable": 6, "unstable": 2, "overload": 1, "underload": 0, "error": 1, "busy": 0}


def test_kern_irregular_spacing_and_other_stamps(tmp_path):
    text = "14.03.2025 10:02:11,5   +12.3 g\n14.03.2025 10:02:12,5 -    0.1   g\n"
    log = read_balance(write(tmp_path, text), "kern")
    assert log.mass * 1e3 == pytest.approx([12.3, -0.1])
    assert log.time[1] - log.time[0] == pytest.approx(1.0)
    log = read_balance(write(tmp_path, "12.5 + 1.000 g\n13.0 + 1.100 g\n"), "kern")
    assert log.origin is None and list(log.time) == [12.5, 13.0]


def test_sics_lines(tmp_path):
    log = read_balance(write(tmp_path, SICS))
    assert log.dialect == "sics"
    assert list(log.status) == [STABLE, UNSTABLE, BUSY, OVERLOAD, UNDERLOAD, ERROR, STABLE]
    assert log.mass * 1e3 == pytest.approx([12.345, 12.350, np.nan, np.nan, np.nan, np.nan, -0.012], nan_ok=True)


def test_csv_with_unit_in_the_header_and_a_status_column(tmp_path):
    text = "timestamp,mass [g],status\n2025-03-14 10:02:11.250,12.345,S\n2025-03-14 10:02:11.350,12.350,D\n" \
           "2025-03-14 10:02:11.450,,overload\n"
    log = read_balance(write(tmp_path, text, "b.csv"))
    assert log.dialect == "csv" and list(log.status) == [STABLE, UNSTABLE, OVERLOAD]
    assert log.line.tolist() == [2, 3, 4]


def test_csv_semicolon_comma_decimal_unit_column_and_relative_seconds(tmp_path):
    text = "Time [s];Weight;Unit\n0,0;1,250;g\n0,5;1,300;\n1,0;0,00135;kg\n"
    log = read_balance(write(tmp_path, text, "b.csv"))
    assert list(log.time) == [0.0, 0.5, 1.0] and log.origin is None
    assert log.mass * 1e3 == pytest.approx([1.25, 1.30, 1.35])
    assert list(log.status) == [STABLE, UNSTABLE, STABLE]  # an empty unit marks a Kern unstable reading


def test_detection():
    assert detect(KERN) == "kern" and detect(SICS) == "sics"
    assert detect("time,mass [g]\n0,1\n") == "csv"
    assert detect("hello world\nfoo bar\n") is None


@pytest.mark.parametrize("text, message", [
    ("2025-03-14 10:02:11.250     +  12.345 g\n2025-03-14 10:02:1", r"balance.txt:2: unreadable line"),
    ("2025-03-14 10:02:11.250     +  12.345 g\n2025-03-14 10:02:11.350     +  12.3#5 g\n",
     r"balance.txt:2: unreadable line \(not a kern reading"),
    ("2025-03-14 10:02:11.250     +  12.345 g\n2025-03-14 10:02:11.350     +  12.350 furlongz\n",
     r"balance.txt:2: unknown unit 'furlongz'"),
    ("2025-03-14 10:02:11.250     +  12.345 g\n2025-03-14 10:02:11.350     +  12.350 m\n",
     r"balance.txt:2: unit 'm' is not a mass"),
    ("2025-03-14 10:02:11.250     +  12.345 g\n14.03.2025 10:02:11     +  12.350 g\n",
     r"balance.txt:2: time stamp .* is not in the form of the first"),
    ("2025-13-14 10:02:11.250     +  12.345 g\n", r"balance.txt:1: time stamp .* is not a valid date"),
])
def test_bad_kern_lines_name_the_line(tmp_path, text, message):
    with pytest.raises(InputError, match=message):
        read_balance(write(tmp_path, text), "kern")


def test_skip_bad_lines_counts_them_as_errors(tmp_path):
    text = KERN + "2025-03-14 10:02:12.250 \x07\x7f garbage\n2025-03-14 10:02:12.350     +   0.500 g\n"
    log = read_balance(write(tmp_path, text), "kern", skip_bad_lines=True)
    assert log.counts()["error"] == 2 and log.mass[-1] == pytest.approx(0.0005)


@pytest.mark.parametrize("text, message", [
    ("time,mass [g]\n0,1\n1,abc\n", r"b.csv:3: cannot read 'abc' as a mass"),
    ("time,mass [g]\n0,1\n1\n", r"b.csv:3: truncated line: no mass"),
    ("time,mass\n0,1\n", r"b.csv:1: no unit for the mass column"),
    ("when,what [g]\n0,1\n", r"b.csv:1: no time column"),
    ("time,mass [g]\n0,1\n1,2,3,4\n", r"b.csv:3: corrupt line"),
])
def test_bad_csv_name_the_line(tmp_path, text, message):
    with pytest.raises(InputError, match=message):
        read_balance(write(tmp_path, text, "b.csv"), "csv")


def test_unknown_or_undetectable_dialect(tmp_path):
    path = write(tmp_path, "hello world\n")
    with pytest.raises(InputError, match="cannot tell the balance log's dialect"):
        read_balance(path)
    with pytest.raises(InputError, match="unknown balance dialect 'scale'"):
        read_balance(path, "scale")


def test_empty_and_missing_files(tmp_path):
    with pytest.raises(InputError, match="the file is empty"):
        read_balance(write(tmp_path, "\n\n"))
    with pytest.raises(InputError, match="no such file"):
        read_balance(tmp_path / "nope.txt")


readings = st.lists(st.tuples(st.integers(-999_999, 9_999_999), st.sampled_from(["stable", "unstable", "overload"])),
                    min_size=1, max_size=40)


def _kern_line(stamp, milligrams, state):
    if state == "overload":
        return f"{stamp}     =Overload=   "
    sign = "-" if milligrams < 0 else "+"
    return f"{stamp} {sign:>4}{abs(milligrams) / 1000:>10.3f} {'g' if state == 'stable' else ' '}"


def _sics_line(stamp, milligrams, state):
    if state == "overload":
        return f"{stamp} S +"
    return f"{stamp} S {'S' if state == 'stable' else 'D'} {milligrams / 1000:>11.3f} g"


@settings(max_examples=60, deadline=None)
@given(values=readings, dialect=st.sampled_from(["kern", "sics"]), pad=st.sampled_from(["", "  ", "\t"]))
def test_property_printed_readings_parse_back(tmp_path_factory, values, dialect, pad):
    start = dt.datetime(2025, 3, 14, 23, 59, 58)
    stamps = [(start + dt.timedelta(milliseconds=100 * i)).isoformat(sep=" ", timespec="milliseconds")
              for i in range(len(values))]
    make = _kern_line if dialect == "kern" else _sics_line
    text = "\r\n".join(make(s, mg, state) + pad for s, (mg, state) in zip(stamps, values)) + "\r\n"
    path = tmp_path_factory.mktemp("bal") / "b.txt"
    path.write_text(text)
    log = read_balance(path, dialect)
    codes = {"stable": STABLE, "unstable": UNSTABLE, "overload": OVERLOAD}
    assert list(log.status) == [codes[s] for _, s in values]
    expected = [mg * 1e-6 if s != "overload" else np.nan for mg, s in values]
    assert log.mass == pytest.approx(expected, nan_ok=True, abs=1e-12)
    assert np.diff(log.time) == pytest.approx(np.full(len(values) - 1, 0.1), abs=1e-9)  # across midnight too


@pytest.mark.parametrize("name", ["rigid-kern", "rigid-sics", "flexible-kern", "flexible-sics"])
def test_the_fast_reader_gives_what_the_line_by_line_reader_gives(generated, name, monkeypatch):
    """Issue 10, item 7: the vectorised path for plain reading lines against the line classifier."""
    import beadflow.lab.readers.balance as balance_module

    folder = generated(name)[0]
    used = []
    real = balance_module._fast_piece
    monkeypatch.setattr(balance_module, "_fast_piece", lambda *a: used.append(real(*a)) or used[-1])
    fast = read_balance(folder / "balance.txt")
    monkeypatch.setattr(balance_module, "_fast_piece", lambda *a: None)
    slow = read_balance(folder / "balance.txt")
    assert used and all(u is not None for u in used) and fast.dialect == slow.dialect
    for field in ("time", "mass", "status", "line"):
        np.testing.assert_array_equal(getattr(fast, field), getattr(slow, field))
    assert fast.origin == slow.origin

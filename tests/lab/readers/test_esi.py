import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from beadflow.errors import InputError
from beadflow.lab.readers.esi import looks_like_esi, read_esi

# Hand-written in the style of a real ESI export: cp1252 (0xB5 is the micro sign), a trailing tab on
# every line, user-named channels with a double space after "Ch.", "(Target) [" vs "(Read)[".
HEADER = (b"Time [s]\tKenobi Ch.  1(Target)[mbar]\tKenobi Ch.  1(Read)[mbar]\tKenobi Ch.  2(Target)[mbar]\t"
          b"Kenobi Ch.  2(Read)[mbar]\thplc(Target) [\xb5l/min]\thplc(Read)[\xb5l/min]\t")
ROWS = [
    b"0.0000\t20.0000\t19.9512\t0.0000\t0.0113\t0.0000\t1.2000\t",
    b"0.1000\t20.0000\t20.0433\t0.0000\t-0.0090\t0.0000\t1.3000\t",
    b"0.2000\t35.5000\t33.1200\t0.0000\t0.0021\t0.0000\t1.3100\t",
    b"0.3000\t35.5000\t35.6012\t0.0000\t0.0040\t0.0000\t1.2900\t",
]


def write(tmp_path, header=HEADER, rows=ROWS, eol=b"\r\n", name="pressure.txt"):
    path = tmp_path / name
    path.write_bytes(eol.join([header, *rows]) + eol)
    return path


def test_reads_the_chosen_channel_in_si(tmp_path):
    log = read_esi(write(tmp_path), read_column="Kenobi Ch. 1(Read)")
    assert log.encoding == "latin-1" and log.dialect == "esi"
    assert log.t == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert log.read == pytest.approx([1995.12, 2004.33, 3312.0, 3560.12])
    assert log.target == pytest.approx([2000.0, 2000.0, 3550.0, 3550.0])
    assert log.columns["target"] == "Kenobi Ch.  1(Target)[mbar]"
    assert "hplc(Read)[µl/min]" in log.header


def test_patterns_ignore_spacing_and_case_and_globs_work(tmp_path):
    path = write(tmp_path)
    assert read_esi(path, read_column="kenobi ch.   1").columns["read"] == "Kenobi Ch.  1(Read)[mbar]"
    assert read_esi(path, read_column="*Ch.*2(Read)*").columns["read"] == "Kenobi Ch.  2(Read)[mbar]"


def test_utf8_export_and_lf_line_ends_also_read(tmp_path):
    path = tmp_path / "p.txt"
    path.write_bytes(b"\n".join([HEADER, *ROWS]).decode("latin-1").encode("utf-8"))
    log = read_esi(path, read_column="Ch. 1")
    assert log.encoding == "utf-8" and len(log.t) == 4


def test_no_target_column_is_fine(tmp_path):
    header = b"Time [s]\tP1(Read)[mbar]\t"
    rows = [b"0.0\t10.0\t", b"0.5\t10.5\t"]
    log = read_esi(write(tmp_path, header, rows), read_column="P1")
    assert log.target is None and log.read == pytest.approx([1000.0, 1050.0])


def test_units_come_from_the_brackets(tmp_path):
    header = b"Time [min]\tP1(Read)[kPa]\tP1(Target)[psi]\t"
    log = read_esi(write(tmp_path, header, [b"1\t2\t1\t"]), read_column="P1")
    assert log.t == pytest.approx([60.0]) and log.read == pytest.approx([2000.0])
    assert log.target == pytest.approx([6894.757], rel=1e-6)


def test_comma_decimal_is_an_option(tmp_path):
    log = read_esi(write(tmp_path, b"Time [s]\tP1(Read)[mbar]\t", [b"0,5\t12,25\t"]), read_column="P1", decimal=",")
    assert log.t == pytest.approx([0.5]) and log.read == pytest.approx([1225.0])


@pytest.mark.parametrize("header, pattern, message", [
    (b"Time [s]\tP1(Read)[mbarr]\t", "P1", "unknown unit 'mbarr'"),
    (b"Time [s]\tF(Read)[\xb5l/min]\t", "F", "is not a pressure"),
    (b"Time [s]\tP1(Read)[mbar]\t", "P2", r"no \(Read\) column matches 'P2'; columns: 'P1\(Read\)\[mbar\]'"),
    (b"Time [s]\tP1(Read)[mbar]\tP11(Read)[mbar]\t", "P1", "matches several"),
    (b"Seconds\tP1(Read)[mbar]\t", "P1", "first column must be 'Time"),
])
def test_header_problems_name_the_file(tmp_path, header, pattern, message):
    path = write(tmp_path, header, [b"0\t1\t1\t"])
    with pytest.raises(InputError, match=rf"pressure.txt[:,].*{message}"):
        read_esi(path, read_column=pattern)


@pytest.mark.parametrize("bad, message", [
    (b"0.2000\t35.5000\t", r"pressure.txt:4: truncated line"),
    (b"0.2000\t35.5000\tabc\t0\t0\t0\t0\t", r"pressure.txt:4: cannot read 'abc' as a number"),
    (b"0.2000\t35.5\t33.1\t0\t0\t0\t0\t7\t8\t", r"pressure.txt:4: .*fields but the header has"),
    (b"0.0500\t35.5\t33.1\t0\t0\t0\t0\t", r"pressure.txt:4: time 0.05 s does not increase"),
])
def test_truncated_or_corrupt_lines_name_the_line(tmp_path, bad, message):
    rows = ROWS[:2] + [bad] + ROWS[3:]
    with pytest.raises(InputError, match=message):
        read_esi(write(tmp_path, rows=rows), read_column="Ch. 1(Read)")


def test_empty_file_and_header_only(tmp_path):
    empty = tmp_path / "empty.txt"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="empty.txt: the file is empty"):
        read_esi(empty, read_column="P1")
    with pytest.raises(InputError, match="no data lines"):
        read_esi(write(tmp_path, rows=[]), read_column="Ch. 1")


def test_detection():
    assert looks_like_esi(HEADER.decode("latin-1") + "\r\n0\t1\t")
    assert not looks_like_esi("2025-03-14 10:00:00.000 + 1.000 g\n")


names = st.text(alphabet=st.sampled_from("ABCXYZabc123 ._-"), min_size=1, max_size=12).filter(
    lambda s: s.strip() and "(" not in s)


@settings(max_examples=40, deadline=None)
@given(name=names, spaces=st.sampled_from(["", " ", "  "]),
       values=st.lists(st.tuples(st.floats(-100, 7000, allow_nan=False), st.floats(0, 7000, allow_nan=False)),
                       min_size=1, max_size=30))
def test_property_written_values_read_back(tmp_path_factory, name, spaces, values):
    folder = tmp_path_factory.mktemp("esi")
    header = f"Time [s]\t{name}(Target){spaces}[mbar]\t{name}(Read){spaces}[mbar]\tFlow(Read)[µl/min]\t"
    rows = [f"{0.1 * i:.4f}\t{tg:.4f}\t{rd:.4f}\t0.0000\t" for i, (rd, tg) in enumerate(values)]
    path = folder / "p.txt"
    path.write_bytes(("\r\n".join([header, *rows]) + "\r\n").encode("cp1252"))
    log = read_esi(path, read_column=f"{name}(Read)")
    assert log.read == pytest.approx(np.round([rd for rd, _ in values], 4) * 100, abs=1e-6)
    assert log.target == pytest.approx(np.round([tg for _, tg in values], 4) * 100, abs=1e-6)

"""Numbers a lab can trust (issue 10, item 6): the bytes hashed are the bytes parsed, level shifts inside a
window are found, duplicated balance lines are reported; and progress of long ingests reaches the caller."""
import hashlib
import json
import re
import shutil

import numpy as np
import pandas as pd
import pytest

from beadflow.lab import steps as st
from beadflow.lab.ingest import IngestSettings, analyse_run, ingest
from tests.lab.conftest import RUNS
from tests.lab.samples import tables, toml_text, write_hand_logs

QUICK = IngestSettings(figure=False)
_KERN = re.compile(r"^(?P<stamp>\S+ \S+) +(?P<sign>[+-]) *(?P<value>\d+\.\d+) (?P<unit>[g ])$")


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _shift_balance(folder, truth, t_shift, grams):
    """Add ``grams`` to every kern reading logged after ``t_shift`` (pressure clock, s)."""
    start = pd.Timestamp("2025-03-14 10:00:00")
    offset = truth["clock_offset_s"]
    path = folder / "balance.txt"
    out = []
    for line in path.read_bytes().decode("ascii").split("\r\n"):
        m = _KERN.match(line)
        if m and (pd.Timestamp(m["stamp"]) - start).total_seconds() - offset > t_shift:
            g = float(m["sign"] + m["value"]) + grams
            line = f"{m['stamp']} {'-' if g < 0 else '+':>4}{abs(g):>9.3f} {m['unit']}"
        out.append(line)
    path.write_bytes("\r\n".join(out).encode("ascii"))


# ------------------------------------------------------------------------------------------ read once
def test_the_hashes_recorded_are_of_the_bytes_parsed(generated, tmp_path, monkeypatch):
    """A raw file changed while ingest runs: ingest.json (and the copied run.toml) describe what was read."""
    folder = tmp_path / "run"
    shutil.copytree(generated("rigid-kern")[0], folder)
    before = {name: _sha(folder / name) for name in ("run.toml", "pressure.txt", "balance.txt")}
    toml_bytes = (folder / "run.toml").read_bytes()
    real = st.find_steps

    def meddle(*args, **kwargs):  # the lab's sync tool rewrites the files half-way through the ingest
        for name in ("pressure.txt", "balance.txt"):
            (folder / name).write_bytes((folder / name).read_bytes().replace(b"1", b"2"))
        (folder / "run.toml").write_bytes(toml_bytes.replace(b'notes = "', b'notes = "changed '))
        return real(*args, **kwargs)

    monkeypatch.setattr(st, "find_steps", meddle)
    analysis = analyse_run(folder, QUICK)
    monkeypatch.setattr(st, "find_steps", real)
    from beadflow.lab.ingest import write_run

    write_run(analysis, tmp_path / "out")
    got = json.loads((tmp_path / "out" / "ingest.json").read_text())["inputs"]
    assert got["run.toml"]["sha256"] == before["run.toml"]
    assert got["pressure"]["sha256"] == before["pressure.txt"]
    assert got["balance"]["sha256"] == before["balance.txt"]
    assert (tmp_path / "out" / "run.toml").read_bytes() == toml_bytes
    assert analysis.inputs == {"run.toml": before["run.toml"], "pressure": before["pressure.txt"],
                               "balance": before["balance.txt"]}
    assert _sha(folder / "pressure.txt") != before["pressure.txt"]  # the files really did change


def test_each_raw_file_is_opened_once(generated, monkeypatch, tmp_path):
    folder = generated("rigid-kern")[0]
    import builtins
    import io
    import pathlib

    opened = []
    real_open, real_io_open = builtins.open, io.open

    def spy(file, *a, **k):
        opened.append(pathlib.Path(file).name if isinstance(file, (str, pathlib.Path)) else None)
        return real_open(file, *a, **k)

    monkeypatch.setattr(builtins, "open", spy)
    monkeypatch.setattr(io, "open", spy)
    ingest(folder, tmp_path / "out", QUICK)
    monkeypatch.setattr(builtins, "open", real_open)
    monkeypatch.setattr(io, "open", real_io_open)
    for name in ("run.toml", "pressure.txt", "balance.txt"):
        assert opened.count(name) == 1, (name, opened)


# ------------------------------------------------------------------------------------------ level shifts
def test_a_level_shift_below_the_emptying_threshold_is_found_and_split(generated, tmp_path):
    """The issue's case: a 0.5 g drop inside a window (below the 1 g beaker threshold)."""
    src, truth = generated("rigid-kern")
    true = pd.DataFrame(truth["steps"])
    k = 6  # a step with a good flow (several g per window)
    t_shift = 0.5 * (true["t_start_s"][k] + true["t_end_s"][k])
    folder = tmp_path / "run"
    shutil.copytree(src, folder)
    _shift_balance(folder, truth, t_shift, -0.5)
    table = analyse_run(folder, QUICK).table
    row = table.iloc[k]
    assert "level-shift" in row["flags"].split(";"), table[["step", "flags"]]
    assert abs(row["q_m3_per_s"] / true["q_window_mean_m3_per_s"][k] - 1) < 0.01
    others = table.drop(index=k)
    assert not others["flags"].str.contains("level-shift").any()
    diag = analyse_run(folder, QUICK).diagnostics[k]
    (shift,) = diag["level_shifts"]
    assert shift["size_kg"] == pytest.approx(-0.5e-3, abs=2e-5) and abs(shift["t_s"] - t_shift) < 0.5


def _noisy_window(rng, n=200, rate=2e-4, noise=2e-6, shift=0.0, at=0.5):
    t = np.arange(n) / 10.0
    y = rate * t + rng.normal(0.0, noise, n)
    y[t > at * t[-1]] += shift
    return t, y


@pytest.mark.parametrize("at", [0.15, 0.5, 0.85])
def test_shifts_of_ten_noise_widths_are_seen_anywhere_in_the_window(at):
    rng = np.random.default_rng(10)
    hits = 0
    for _ in range(20):
        t, y = _noisy_window(rng, shift=-20e-6, at=at)  # 20 mg on 2 mg noise
        found = st.level_shifts(t, y, st.fit_rate(t, y))
        hits += len(found) == 1 and abs(found[0]["t_s"] - at * t[-1]) < 1.0
    assert hits >= 19


def test_clean_windows_rarely_raise_a_false_alarm():
    rng = np.random.default_rng(11)
    alarms = 0
    for _ in range(400):
        t, y = _noisy_window(rng)
        alarms += bool(st.level_shifts(t, y, st.fit_rate(t, y)))
    assert alarms <= 4  # below 1 % of clean windows


@pytest.mark.parametrize("name", sorted(RUNS))
def test_no_level_shift_flags_on_the_clean_generated_runs(generated, name):
    table = analyse_run(generated(name)[0], QUICK).table
    assert not table["flags"].str.contains("level-shift").any(), table[["step", "flags"]]


# ------------------------------------------------------------------------------------------ duplicates
def _hand_run(folder, rate=2e-4, duplicate=()):
    write_hand_logs(folder, rate=rate, duplicate=duplicate)
    tab = tables(**{"pressure.read_column": "P(Read)", "fluid.density": "1000 kg/m^3"})
    (folder / "run.toml").write_text(toml_text(tab))
    return folder


def test_duplicated_balance_lines_are_reported_with_their_line_numbers(tmp_path):
    folder = _hand_run(tmp_path / "run", duplicate=(99, 250))  # lines 100 and 251 logged twice
    analysis = analyse_run(folder, QUICK)
    (warning,) = [w for w in analysis.warnings if "duplicated" in w]
    assert "balance.txt" in warning and "101" in warning and "253" in warning and "2 " in warning
    assert analysis.table["q_m3_per_s"].to_numpy() == pytest.approx([2e-7, 2e-7], rel=1e-9)
    ingest(folder, tmp_path / "out", QUICK)
    saved = json.loads((tmp_path / "out" / "ingest.json").read_text())
    assert warning in saved["warnings"]
    clean = analyse_run(_hand_run(tmp_path / "clean"), QUICK)
    assert not [w for w in clean.warnings if "duplicated" in w]


# ------------------------------------------------------------------------------------------ progress
def test_progress_reaches_the_caller_in_chunks(generated, tmp_path, monkeypatch):
    import beadflow.lab.readers.base as base

    monkeypatch.setattr(base, "CHUNK", 1 << 14)
    folder, truth = generated("rigid-kern")
    events = []
    ingest(folder, tmp_path / "out", IngestSettings(), monitor=lambda task, done, total: events.append((task, done, total)))
    by_task = {}
    for task, done, total in events:
        by_task.setdefault(task, []).append((done, total))
    sizes = {"pressure.txt": (folder / "pressure.txt").stat().st_size,
             "balance.txt": (folder / "balance.txt").stat().st_size}
    for name, size in sizes.items():
        (task,) = [t for t in by_task if name in t]
        seen = by_task[task]
        assert len(seen) > 3 and seen[-1] == (size, size)
        assert all(b[0] >= a[0] for a, b in zip(seen, seen[1:]))
    (steps,) = [t for t in by_task if "steps" in t]
    assert by_task[steps][-1] == (len(truth["steps"]), len(truth["steps"]))
    assert any("figure" in t for t in by_task)

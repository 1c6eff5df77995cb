"""Issue 9's cleanups in the lab layer, each checked by what it promised."""
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from tests.lab.samples import make_simulation

ROOT = Path(__file__).resolve().parents[2]


def _python(code):
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_importing_the_lab_package_imports_none_of_its_modules():
    out = _python("import sys, beadflow.lab; print(sorted(m for m in sys.modules if m.startswith('beadflow.lab.')))")
    assert out.strip() == "[]"


def test_the_public_names_of_the_lab_package_still_work():
    out = _python("from beadflow.lab import Scene, IngestSettings, RunAnalysis, analyse_run, write_run, load_steps, "
                  "Simulation, Artefacts, water_density, water_viscosity, water_properties\n"
                  "import beadflow.lab as lab; print(sorted(lab.__all__) == sorted(dir(lab)) or dir(lab))\n"
                  "print(lab.Scene.__module__, lab.analyse_run.__module__)")
    assert out.splitlines() == ["True", "beadflow.lab.scene beadflow.lab.ingest"]
    with pytest.raises(AttributeError, match="no_such_name"):
        import beadflow.lab as lab

        lab.no_such_name


def test_the_generated_run_toml_round_trips_any_text():
    notes = 'quote " backslash \\ tab \t newline \n DEL \x7f unicode ü – <script>'
    sim = make_simulation(artefacts={}, steps=2, changes={"run.notes": notes, "extra.nested": {"a": 1, "b": [1.5]}})
    from beadflow.lab.simulate import run_toml

    data = tomllib.loads(run_toml(sim))
    assert data["run"]["notes"].startswith(notes + " | SYNTHETIC")
    assert data["extra"]["nested"] == {"a": 1, "b": [1.5]}
    assert list(data)[:4] == ["run", "files", "clock", "pressure"]


def test_qc_figure_is_drawn_through_beadflow_plotting(generated, tmp_path, monkeypatch):
    import beadflow.plotting as plotting
    from beadflow.lab.ingest import IngestSettings, analyse_run
    from beadflow.lab.qc import qc_figure

    calls = []
    real = plotting.save_figure
    monkeypatch.setattr(plotting, "save_figure", lambda fig, path, **kw: calls.append(path) or real(fig, path, **kw))
    qc_figure(analyse_run(generated("rigid-kern")[0], IngestSettings(figure=False)), tmp_path / "qc.png")
    assert calls == [tmp_path / "qc.png"]
    source = (ROOT / "src" / "beadflow" / "lab" / "qc.py").read_text()
    assert "pyplot" not in source and "matplotlib.use" not in source

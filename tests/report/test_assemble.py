"""Parts of the report's assembly that need no campaign: the reproduce block, the section list."""
import subprocess
from pathlib import Path
from types import SimpleNamespace

import pytest

from beadflow.report import assemble as asm


def _git(*args, cwd):
    subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True,
                   env={"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@x", "GIT_COMMITTER_NAME": "t",
                        "GIT_COMMITTER_EMAIL": "t@x", "HOME": str(cwd), "PATH": "/usr/bin:/bin"})


@pytest.fixture
def project(tmp_path):
    (tmp_path / "lab").mkdir()
    (tmp_path / "lab" / "pipeline.toml").write_text("[campaign]\n")
    return tmp_path


def test_reproduce_clones_the_real_remote_without_credentials(project):
    _git("init", "-q", cwd=project)
    _git("add", ".", cwd=project)
    _git("commit", "-qm", "x", cwd=project)
    _git("remote", "add", "origin", "https://alice:s3cret@git.example.org/lab/beads.git", cwd=project)
    pl = SimpleNamespace(path=project / "lab" / "pipeline.toml", root=project / "lab")
    text = asm.reproduce_commands(pl, {"commit": "abc123"})
    first = text.splitlines()[0]
    assert first == "git clone https://git.example.org/lab/beads.git beadflow && cd beadflow && git checkout abc123"
    assert "s3cret" not in text and "<this repository>" not in text
    assert "beadflow run lab/pipeline.toml --force" in text  # the file's path inside the clone


def test_reproduce_without_a_remote_goes_to_the_project(project):
    _git("init", "-q", cwd=project)
    pl = SimpleNamespace(path=project / "lab" / "pipeline.toml", root=project / "lab")
    first = asm.reproduce_commands(pl, {"commit": "abc123"}).splitlines()[0]
    assert first.startswith(f"cd {Path(project).resolve()} && git checkout abc123")
    first = asm.reproduce_commands(pl, {}).splitlines()[0]
    assert first.startswith(f"cd {project / 'lab'}") and "not a git work tree" in first


def test_sections_are_a_list_of_named_builders():
    names = [b.__name__ for b in asm.SECTIONS]
    assert names[0] == "summary_section" and names[-1] == "reproduce_section"
    assert all(callable(b) and b.__doc__ for b in asm.SECTIONS)


def test_stage_warnings_are_put_in_the_display_units():
    from beadflow.report.format import DisplayUnits

    text = ("the model's strain exceeds the small-strain limit at 6 of the 18 measured pressures (from 1.841e+04 Pa): "
            "outside the model's validity; q = 1.7e-07 m^3/s, step 3, 0.2 strain")
    got = asm.in_units(text, DisplayUnits())
    assert got == ("the model's strain exceeds the small-strain limit at 6 of the 18 measured pressures (from 184.1 "
                   "mbar): outside the model's validity; q = 10.20 mL/min, step 3, 0.2 strain")
    assert asm.in_units(text, DisplayUnits(pressure_unit="kPa")).count("18.41 kPa") == 1


def test_every_effect_has_words_in_the_ledger():
    from beadflow.model.options import EFFECTS
    from beadflow.report.assemble import EFFECT_WORDS

    assert set(EFFECT_WORDS) == set(EFFECTS)


def test_check_points_are_the_ends_the_middle_and_the_hardest_of_each_resolution():
    import numpy as np

    P = np.array([5.0, 1.0, 3.0, 2.0, 4.0, 6.0, 7.0])  # not sorted: the picks are by pressure
    est = np.array([1e-9, 1e-12, 4e-9, 1e-10, 2e-14, 1e-13, 3e-14])
    nodes = np.array([128, 128, 128, 128, 256, 256, 256])
    # lowest P (1), middle (4 -> index 4), highest (7 -> index 6); largest error at 128 nodes (index 2) and
    # at 256 (index 5)
    assert asm.check_points(P, est, nodes).tolist() == [1, 2, 4, 5, 6]
    assert asm.check_points(P[:1], est[:1], nodes[:1]).tolist() == [0]


def _one_run_campaign(tmp_path):
    """A Campaign-like object with one predicted run: the example sleeve at its set pressures."""
    import numpy as np
    import pandas as pd

    from beadflow.report.format import DisplayUnits

    run = Path(__file__).resolve().parents[2] / "data" / "raw" / "example" / "silicone-sleeve"
    p = np.array([4e3, 8e3, 1.6e4, 3.2e4])
    pred = SimpleNamespace(summary={"run": {"folder": str(run)}},
                           table=pd.DataFrame({"point": "step", "p_inlet_Pa": p}),
                           effects={"ledgers": [{"solve_options": {"wall": "membrane", "gravity": "on",
                                                                   "bending": "on"}}]})
    return SimpleNamespace(fit={"Phi": 0.15, "E_s_Pa": 2.5e4}, settings={"solver": {"rtol": 1e-8}},
                           preds={"sleeve": pred}, units=DisplayUnits(), data={})


def test_the_solver_check_compares_newton_fd_at_its_points(tmp_path):
    import numpy as np

    from beadflow.model.solve import solve

    c = _one_run_campaign(tmp_path)
    got = asm.solver_check(c)
    # the ends and the middle (4e3, 1.6e4, 3.2e4 Pa), and 8e3 Pa only if it is the hardest at a resolution
    assert got["n_points"] == 4 and got["n_points_newton_fd"] in (3, 4)
    assert 0 < got["max_diff_newton_fd"] <= asm.NEWTON_FD_TOL  # the two methods agree to newton-fd's accuracy
    # the same difference as newton-fd's own answer at the worst point
    w = got["worst_newton_fd"]
    from beadflow.lab.scene import Scene

    kw = Scene.load(Path(c.preds["sleeve"].summary["run"]["folder"]) / "run.toml").model_inputs(2.5e4, w["p_inlet_Pa"])
    kw.update(Phi=0.15, wall="membrane", profiles=False)
    a, b = solve(rtol=1e-8, **kw).Q, solve(method="newton-fd", **kw).Q
    assert np.isclose(abs(b / a - 1), w["difference"], rtol=1e-6)
    assert "warning" not in str(asm.solver_section(c))


def test_the_solver_check_says_when_the_methods_disagree(tmp_path, monkeypatch):
    import numpy as np

    import beadflow.model.solve as model_solve

    real = model_solve.solve

    def skewed(*args, **kw):  # a newton-fd that solves another model: 0.5 % off at the highest pressure
        r = real(*args, **kw)
        if kw.get("method") == "newton-fd":
            P = np.asarray(kw["P"], dtype=float)
            r.Q = np.asarray(r.Q) * np.where(P == P.max(), 1.005, 1.0)
        return r

    monkeypatch.setattr(model_solve, "solve", skewed)
    c = _one_run_campaign(tmp_path)
    sec = str(asm.solver_section(c))
    assert c.data["solver"]["max_diff_newton_fd"] > 4e-3
    assert "the two methods disagree: sleeve at 320.0 mbar" in sec

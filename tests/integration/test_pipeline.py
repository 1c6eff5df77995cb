"""beadflow run on the bundled example: caching, what reruns, reproducibility, interruption, the report."""
import base64
import html.parser
import json
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from beadflow import pipeline as pipe
from beadflow.cli import app
from beadflow.report.build import comparable

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()
#: every test here runs the whole example campaign (minutes on a loaded 2-core machine)
pytestmark = pytest.mark.slow


#: A run of the campaign that stops inside ``stage`` (argv[2]) at the first tick of its own progress that is
#: neither its start nor its end, prints ``KILL ME`` there and waits to be killed: a test kills it at a known
#: moment of the stage's work, not after a guessed delay.
RUN_TO_KILL = """
import contextlib, signal, sys
from beadflow import pipeline

path, target = sys.argv[1], sys.argv[2]

def say(msg):
    print(msg, file=sys.stderr, flush=True)

@contextlib.contextmanager
def progress(stage):
    def tick(done, total, what=None):
        if stage == target and done > 0 and (total is None or done < total):
            say(f"{stage}: KILL ME at {done}/{total}")
            while True:
                signal.pause()
    yield tick

pipeline.run(path, say=say, progress=progress)
say("finished")
"""


def kill_inside(path: Path, stage: str, env=None) -> list[str]:
    """Run the campaign of ``path`` in a child process, SIGKILL it inside ``stage``'s work (see
    :data:`RUN_TO_KILL`) and return the lines it printed."""
    proc = subprocess.Popen([sys.executable, "-c", RUN_TO_KILL, str(path), stage], stderr=subprocess.PIPE, text=True,
                            env=env)
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if line.startswith(f"{stage}: KILL ME"):
            proc.send_signal(signal.SIGKILL)
            break
    proc.wait(timeout=120)
    assert proc.returncode == -signal.SIGKILL, f"{stage} ended without a progress tick inside it: {lines}"
    return lines


def make_campaign(where: Path) -> Path:
    shutil.copytree(ROOT / "data" / "raw" / "example", where / "raw", ignore=shutil.ignore_patterns("*.scene.toml"))
    text = (ROOT / "pipeline.toml").read_text()
    for old, new in (('raw = "data/raw/example"', 'raw = "raw"'), ('processed = "data/processed/example"', 'processed = "processed"'),
                     ("band_samples = 200", "band_samples = 40"), ("grid_points = 120", "grid_points = 40"),
                     ("map_resolution = 60", "map_resolution = 16")):
        assert old in text
        text = text.replace(old, new)
    (where / "pipeline.toml").write_text(text)
    return where / "pipeline.toml"


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    path = make_campaign(tmp_path_factory.mktemp("campaign"))
    res = runner.invoke(app, ["run", str(path)])
    assert res.exit_code == 0, res.output
    return path


def ran(path, *args):
    res = runner.invoke(app, ["run", str(path), *args])
    assert res.exit_code == 0, res.output
    # "STAGE: running (REASONS)", or "..., beside OTHER" for a stage run at once with the one before it
    return [m[1] for line in res.stderr.splitlines() if (m := re.fullmatch(r"(.+?): running \(.*\)(, beside .+)?", line))]


def test_the_main_command_leaves_the_report(campaign):
    out = campaign.parent / "reports" / "example"
    assert {p.name for p in out.iterdir() if not p.name.startswith(".")} == {"report.html", "report.json", "report.pdf"}
    assert (out / "report.pdf").read_bytes()[:5] == b"%PDF-"
    data = json.loads((out / "report.json").read_text())
    assert data["fit"]["Phi"] == pytest.approx(0.15, rel=0.05) and data["fit"]["E_s_Pa"] == pytest.approx(2.5e4, rel=0.05)
    assert data["predictions"]["silicone-sleeve"]["verdicts"]["data"]["verdict"] == "no plateau"
    assert data["predictions"]["rigid-syringe"]["verdicts"]["data"]["verdict"] == "plateau"


def test_a_second_run_skips_every_stage(campaign):
    assert ran(campaign) == []
    assert all(not stale for _, stale, _ in pipe.status(campaign))


def test_changing_one_raw_file_reruns_only_what_depends_on_it(campaign, tmp_path):
    shutil.copytree(campaign.parent, tmp_path, dirs_exist_ok=True)  # the finished campaign, moved
    path = tmp_path / "pipeline.toml"
    log = tmp_path / "raw" / "silicone-sleeve" / "balance.txt"
    before = pipe.status(path)
    log.write_bytes(log.read_bytes())  # touched, same bytes: content-addressed, nothing is stale
    assert pipe.status(path) == before
    with open(log, "ab") as fh:
        fh.write(b"\r\n")  # a blank line at the end: the bytes change, the data do not
    stale = {name: reasons for name, st, reasons in pipe.status(path) if st}
    assert set(stale) == {"ingest:silicone-sleeve", "predict:silicone-sleeve", "report"}
    assert "input changed: raw/silicone-sleeve/balance.txt" in stale["ingest:silicone-sleeve"][0]
    assert sorted(ran(path)) == sorted(["ingest:silicone-sleeve", "predict:silicone-sleeve", "report"])


def test_reruns_reproduce_every_number(campaign, tmp_path):
    first = comparable(campaign.parent / "reports" / "example" / "report.json")
    res = runner.invoke(app, ["run", str(campaign), "--force"])
    assert res.exit_code == 0, res.output
    again = comparable(campaign.parent / "reports" / "example" / "report.json")
    assert again == first
    data = json.loads((campaign.parent / "reports" / "example" / "report.json").read_text())
    assert set(data["volatile_keys"]) >= {"when", "created_utc", "elapsed_s"}


class _Report(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.images, self.ids, self.external = [], set(), []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        for key in ("src", "href"):
            v = a.get(key, "")
            if v.startswith(("http:", "https:", "//")) or (tag in ("script", "link") and v):
                self.external.append(v)
        if tag == "img":
            self.images.append(a["src"])


def test_the_html_report_is_self_contained_and_has_every_figure(campaign):
    out = campaign.parent / "reports" / "example"
    page = _Report()
    page.feed((out / "report.html").read_text())
    assert page.external == []
    data = json.loads((out / "report.json").read_text())
    assert len(page.images) == len(data["figures"]) >= 7
    for src in page.images:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert {"summary", "prediction", "fit", "validity", "regime-map", "effects", "ingest", "solver", "provenance",
            "reproduce"} <= page.ids
    text = (out / "report.html").read_text()
    for needle in ("git commit", "pipeline.toml sha256", "sha256", "beadflow run pipeline.toml --force", "wall_compliance"):
        assert needle in text
    # issue 20: a parity plot; the transient of each run on the wall it is predicted with, said where it is shown
    assert {"parity", "transient-silicone-sleeve", "transient-rigid-syringe"} <= set(data["figures"])
    walls = {name: p["wall"] for name, p in data["predictions"].items()}
    assert data["transient"]["models"]["silicone-sleeve"]["wall"] == walls["silicone-sleeve"] == "coupled"
    assert "<h3>silicone-sleeve (coupled wall)</h3>" in text


def test_an_interrupted_run_leaves_no_corrupt_outputs_and_recovers(tmp_path):
    path = make_campaign(tmp_path)
    kill_inside(path, "predict:silicone-sleeve")  # in the middle of the long stage
    processed = tmp_path / "processed"
    assert not (processed / "predict" / "silicone-sleeve").exists()  # no half-written output
    lock = json.loads((processed / "pipeline.lock.json").read_text())
    assert "predict:silicone-sleeve" not in lock and "fit" in lock
    status = dict((n, s) for n, s, _ in pipe.status(path))
    assert not status["fit"] and status["predict:silicone-sleeve"] and status["report"]
    # the finished stages are kept; the interrupted one and those after it run
    assert sorted(ran(path)) == sorted(["predict:silicone-sleeve", "predict:rigid-syringe", "report"])
    assert not list(processed.rglob(".*.tmp"))
    assert all(not s for _, s, _ in pipe.status(path))


def test_run_only_one_stage_and_unknown_stage(campaign):
    assert ran(campaign, "--only", "report", "--force") == ["report"]
    res = runner.invoke(app, ["run", str(campaign), "--only", "fitt"])
    assert res.exit_code == 2 and "allowed:" in res.stderr and "ingest:rigid-syringe" in res.stderr

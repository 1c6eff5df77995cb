"""Regenerate docs/report-screenshot.png: the top of the example report, rendered by headless Chromium.

    .venv/bin/python tools/report_screenshot.py [--report REPORT_HTML]

Without ``--report`` it builds the bundled example's report first (``beadflow run`` on a temporary copy of
``data/raw/example`` and ``pipeline.toml``; the repository is not touched). Beside the picture it writes
``docs/report-screenshot.json``: the report's section titles and the beadflow version it shows, which
``tests/report/test_render.py`` compares with the report of today's code (so a stale picture fails).
Needs ``chromium`` (``apt-get install chromium``).
"""
from __future__ import annotations

import argparse
import html
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PNG = ROOT / "docs" / "report-screenshot.png"
SIDECAR = PNG.with_suffix(".json")
WINDOW = (1150, 1450)  # pixels: the title, the contents and the summary


def section_titles(report_html: Path) -> list[str]:
    """The ``<h2>`` titles of a report, in order."""
    text = report_html.read_text(encoding="utf-8")
    return [html.unescape(t) for t in re.findall(r"<h2 id='[^']*'>(.*?)</h2>", text)]


def build_example(where: Path) -> Path:
    """The example campaign's report.html, built in ``where``."""
    sys.path.insert(0, str(ROOT / "src"))
    from beadflow import pipeline

    shutil.copytree(ROOT / "data" / "raw" / "example", where / "data" / "raw" / "example",
                    ignore=shutil.ignore_patterns("*.scene.toml"))
    shutil.copy2(ROOT / "pipeline.toml", where / "pipeline.toml")
    pipeline.run(where / "pipeline.toml", say=lambda m: print(m, file=sys.stderr))
    return where / "reports" / "example" / "report.html"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--report", type=Path, help="an existing report.html (default: build the example's)")
    args = ap.parse_args()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if chromium is None:
        raise SystemExit("tools/report_screenshot.py: headless Chromium is needed (apt-get install chromium)")
    with tempfile.TemporaryDirectory() as tmp:
        report = args.report.resolve() if args.report else build_example(Path(tmp))
        shot = Path(tmp) / "shot.png"
        subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                        f"--window-size={WINDOW[0]},{WINDOW[1]}", f"--screenshot={shot}", report.as_uri()],
                       check=True, capture_output=True, timeout=300)
        shutil.copyfile(shot, PNG)
        version = re.search(r"beadflow (\S+) ·", report.read_text(encoding="utf-8"))
        SIDECAR.write_text(json.dumps({"sections": section_titles(report), "window_px": list(WINDOW),
                                       "beadflow": version.group(1) if version else None}, indent=2) + "\n")
    print(f"wrote {PNG.relative_to(ROOT)} and {SIDECAR.relative_to(ROOT)}")


if __name__ == "__main__":
    main()

"""One implementation: no compiled or compilable file in the package, and the build is pyproject.toml alone."""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_no_compiled_sources_and_no_setup_py():
    src = ROOT / "src"
    compiled = [p for p in src.rglob("*") if p.suffix in (".c", ".h", ".pyx", ".pxd", ".so", ".pyd", ".cpp")]
    assert compiled == [] and not (ROOT / "setup.py").exists()
    toml = (ROOT / "pyproject.toml").read_text()
    assert 'build-backend = "setuptools.build_meta"' in toml and "ext_modules" not in toml

"""The built wheel, installed outside the checkout, runs the CLI and the README's Python API
examples on its own presets and sample."""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from tests.support.paths import PROJECT_ROOT
from tests.support.readme import python_examples

pytestmark = pytest.mark.slow  # a wheel build and an install: about 30 s

SOURCE_FILES = ("pyproject.toml", "setup.py", "README.md")
SOURCE_FOLDERS = ("lanetrack", "app", "configs", "sample_videos")


def run(*argv: str | Path, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in argv], cwd=cwd, capture_output=True, text=True, timeout=300, check=False)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel pip builds from a copy of the sources (the build leaves nothing in the checkout)."""
    root = tmp_path_factory.mktemp("wheel")
    source = root / "source"
    for name in SOURCE_FOLDERS:
        shutil.copytree(PROJECT_ROOT / name, source / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in SOURCE_FILES:
        shutil.copy2(PROJECT_ROOT / name, source / name)
    built = run(sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", root / "dist", source, cwd=root)
    assert built.returncode == 0, built.stderr
    return next((root / "dist").glob("lanetrack-*.whl"))


def test_wheel_holds_the_presets_and_sample_and_no_top_level_app(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"lanetrack/presets/udacity.toml", "lanetrack/presets/p1.toml", "lanetrack/presets/udacity_camera.json",
            "lanetrack/sample/sample.mp4", "lanetrack/sample/sample.truth.jsonl", "lanetrack_cli/cli.py"} <= names
    assert not [name for name in names if name.startswith(("app/", "configs/", "sample_videos/", "tests/", "scripts/"))]


def test_installed_wheel_runs_outside_the_checkout(wheel, tmp_path):
    # a fresh venv; the dependencies come from this one's site-packages (a .pth), the project only
    # from the wheel, so nothing of the checkout is importable
    venv = tmp_path / "venv"
    assert run(sys.executable, "-m", "venv", "--without-pip", venv, cwd=tmp_path).returncode == 0
    python, lanetrack = venv / "bin" / "python", venv / "bin" / "lanetrack"
    site = run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])", cwd=tmp_path).stdout.strip()
    Path(site, "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    installed = run(sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "-q", wheel, cwd=tmp_path)
    assert installed.returncode == 0, installed.stderr

    version = run(lanetrack, "--version", cwd=tmp_path)
    assert version.returncode == 0 and version.stdout.startswith("lanetrack 0."), version.stderr
    sample = run(lanetrack, "process", "--frames", "5", "--quiet", cwd=tmp_path)
    assert sample.returncode == 0, sample.stderr
    assert "5 frames, lanes found on 5" in sample.stdout and (tmp_path / "out" / "sample_lanes.mp4").stat().st_size
    clip = tmp_path / "out" / "sample_lanes.mp4"
    p1 = run(lanetrack, "process", "--config", "p1", clip, "-o", "p1.mp4", "--quiet", cwd=tmp_path)
    assert p1.returncode == 0 and (tmp_path / "p1.mp4").stat().st_size, p1.stderr
    shown = run(lanetrack, "config", "show", "--config", "udacity", cwd=tmp_path)
    assert shown.returncode == 0 and 'name = "udacity"' in shown.stdout
    assert f"{venv}/lib" in shown.stdout  # the calibration is the installed preset's
    for example in python_examples(PROJECT_ROOT / "README.md", "## Python API"):  # the API from the wheel
        ran = run(python, "-c", example, cwd=tmp_path)
        assert ran.returncode == 0 and ran.stdout, ran.stderr
    no_app = run(python, "-c", "import app", cwd=tmp_path)
    assert no_app.returncode == 1 and "No module named 'app'" in no_app.stderr

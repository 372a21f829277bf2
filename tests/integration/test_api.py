"""The Python examples of the README ("Python API") and of docs/rerun.md (reading a recording
back) run as written in a folder with nothing of the checkout, and give what the commands give."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.support.paths import PROJECT_ROOT
from tests.support.readme import python_examples


def _run(example: str, cwd) -> list[str]:
    return subprocess.run([sys.executable, "-c", example], cwd=cwd, capture_output=True, text=True, check=True,
                          timeout=300).stdout.splitlines()


@pytest.mark.slow
def test_readme_examples_run(tmp_path):
    examples = python_examples(PROJECT_ROOT / "README.md", "## Python API")
    assert len(examples) == 2
    printed = [_run(example, tmp_path) for example in examples]
    assert [line.split()[:2] for line in printed[0]] == [[str(i), "sliding_window" if i == 0 else "look_ahead"]
                                                        for i in range(5)]
    assert printed[1][0].startswith("25 frames, lanes found on 25 (100.0%)")
    records = [json.loads(line) for line in (tmp_path / "out" / "api.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in records] == list(range(25)) and (tmp_path / "out" / "api.mp4").stat().st_size > 0
    assert [r["offset_m"] for r in records[:5]] == [float(line.split()[2]) for line in printed[0]]


@pytest.mark.slow
def test_a_recording_is_read_back_as_the_docs_say(tmp_path):
    [example] = python_examples(PROJECT_ROOT / "docs" / "rerun.md", "## Reading a recording back in Python")
    (tmp_path / "out").mkdir()
    telemetry = tmp_path / "out" / "video.jsonl"
    saved = subprocess.run([sys.executable, "-m", "lanetrack_cli", "process", "--frames", "30", "--no-video", "--quiet",
                            "--telemetry", str(telemetry), "--save", str(tmp_path / "out" / "video.rrd")],
                           cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False)
    assert saved.returncode == 0, saved.stderr
    printed = _run(example, tmp_path)
    offsets = {record["frame"]: record["offset_m"] for record in map(json.loads, telemetry.read_text().splitlines())}
    assert printed[0] == f"30 frames, offset at frame 0: {offsets[0]} m"

"""The README's "Python API" examples run as written, and give what the commands give."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest

from tests.support.paths import PROJECT_ROOT

SECTION = re.compile(r"^## Python API\n(.*?)^## ", re.DOTALL | re.MULTILINE)
EXAMPLE = re.compile(r"^```python\n(.*?)^```", re.DOTALL | re.MULTILINE)


@pytest.mark.slow
def test_readme_examples_run(tmp_path):
    section = SECTION.search((PROJECT_ROOT / "README.md").read_text(encoding="utf-8")).group(1)
    examples = EXAMPLE.findall(section)
    assert len(examples) == 2
    for folder in ("sample_videos", "configs"):  # the paths the examples name, in a clean folder
        os.symlink(PROJECT_ROOT / folder, tmp_path / folder)
    printed = [subprocess.run([sys.executable, "-c", example], cwd=tmp_path, capture_output=True, text=True,
                              check=True, timeout=300).stdout.splitlines() for example in examples]
    assert [line.split()[:2] for line in printed[0]] == [[str(i), "sliding_window" if i == 0 else "look_ahead"]
                                                        for i in range(5)]
    assert printed[1][0].startswith("25 frames, lanes found on 25 (100.0%)")
    records = [json.loads(line) for line in (tmp_path / "out" / "api.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in records] == list(range(25)) and (tmp_path / "out" / "api.mp4").stat().st_size > 0
    assert [r["offset_m"] for r in records[:5]] == [float(line.split()[2]) for line in printed[0]]

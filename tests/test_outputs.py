"""Small text outputs (reports, calibration) take their name only when complete."""

from __future__ import annotations

import pytest

from lanetrack.outputs import OutputExistsError, write_text_output


def test_text_output_is_checked_written_whole_and_never_half(tmp_path):
    target = tmp_path / "sub" / "report.json"
    write_text_output(target, "{}\n", overwrite=False)
    assert target.read_text(encoding="utf-8") == "{}\n"
    with pytest.raises(OutputExistsError):
        write_text_output(target, "new", overwrite=False)
    write_text_output(target, "new", overwrite=True)
    assert target.read_text(encoding="utf-8") == "new"
    with pytest.raises(UnicodeEncodeError):
        write_text_output(target, "\udcff", overwrite=True)  # a write that fails halfway
    assert target.read_text(encoding="utf-8") == "new"
    assert sorted(p.name for p in target.parent.iterdir()) == ["report.json"]

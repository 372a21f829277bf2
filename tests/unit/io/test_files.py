"""Outputs: small text outputs (reports, calibration) take their name only when complete, and
the write-behind thread the video and Rerun sinks share hands over every item and every error."""

from __future__ import annotations

import pytest

from lanetrack.io.files import OutputExistsError, WriteBehind, write_text_output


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


def test_write_behind_hands_over_in_order_then_finishes():
    seen, finished = [], []
    writer = WriteBehind(seen.append, name="test-writer", maxsize=2, finish=lambda: finished.append(True))
    for item in range(20):
        writer.put(item)
    writer.close()
    assert seen == list(range(20)) and finished == [True] and writer.error is None
    writer.close()  # a second close is harmless


def test_write_behind_keeps_the_first_error_and_drains_the_rest():
    seen = []

    def consume(item: int) -> None:
        if item == 3:
            raise OSError("disk full")
        seen.append(item)

    writer = WriteBehind(consume, name="test-writer", maxsize=2)
    for item in range(10):  # would block forever if the queue stopped being drained
        writer.put(item)
    writer.close()
    assert seen == [0, 1, 2] and isinstance(writer.error, OSError)

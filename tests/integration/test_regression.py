"""The pipeline's results are pinned: speed-ups must reproduce the lane boundaries of the reference
telemetry (tests/data, made by scripts/make_reference.py from the unoptimized pipeline) within
BOUNDARY_TOLERANCE_PX, on the real clip and on the synthetic one."""

from __future__ import annotations

import math

import pytest

from lanetrack.outputs.telemetry import read_records
from tests.support.paths import require
from tests.support.reference import CASES, FIELDS, reference_path

BOUNDARY_TOLERANCE_PX = 0.5
SIDES = ("left_x", "right_x")
SHOWN_MISMATCHES = 8


def _mismatches(actual: list[dict], expected: list[dict]) -> list[tuple[float, str]]:
    """(deviation px, where) of every boundary value that moved by more than the tolerance;
    a value that became known or unknown counts as an infinite deviation."""
    found = []
    for got, want in zip(actual, expected, strict=True):
        assert got["rows"] == want["rows"], f"frame {want['frame']}: telemetry rows changed"
        for side in SIDES:
            for row, x, ref in zip(want["rows"], got[side], want[side], strict=True):
                deviation = math.inf if (x is None) != (ref is None) else abs(x - ref) if x is not None else 0.0
                if deviation > BOUNDARY_TOLERANCE_PX:
                    found.append((deviation, f"frame {want['frame']} {side} row {row}: {x} vs reference {ref}"))
    return found


@pytest.mark.parametrize("case", list(CASES))
def test_boundaries_match_reference(case: str) -> None:
    needs, make_records = CASES[case]
    if needs is not None:
        require(needs)
    expected = read_records(reference_path(case))
    actual = make_records()
    assert [list(record) for record in actual] == [list(FIELDS)] * len(expected), "frame count or fields changed"
    moved = sorted(_mismatches(actual, expected), reverse=True)
    assert not moved, (f"{len(moved)} boundary values moved by more than {BOUNDARY_TOLERANCE_PX} px, the largest"
                       " first (regenerate with `python -m scripts.make_reference` only if the change is meant):\n"
                       + "\n".join(where for _, where in moved[:SHOWN_MISMATCHES]))


def test_reference_covers_detections() -> None:
    """The synthetic reference pins real boundaries, not a run of undetected frames."""
    records = read_records(reference_path("synthetic"))
    assert records and all(x is not None for record in records for side in SIDES for x in record[side])

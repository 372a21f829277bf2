"""Scoring: perfect on the truth itself, worse by the right amount when perturbed."""

from __future__ import annotations

import argparse
import copy
import json

import pytest
from lanetrack_cli.commands import eval as eval_cmd
from lanetrack_cli.errors import UserError

from lanetrack.geometry.measure import radius_from_curvature
from lanetrack.outputs.tusimple import tusimple_record
from lanetrack.tools.evaluate import evaluate, format_report

ROWS = list(range(460, 720))
FRAMES = 20


def truth_records() -> list[dict]:
    """A right-bending lane (R 800 m) with a drifting vehicle; x linear in the row."""
    out = []
    for frame in range(FRAMES):
        offset = 0.01 * frame
        curvature = 1 / 800
        out.append({
            "frame": frame, "time_s": frame / 25, "detected": True, "source": "truth",
            "curvature_1pm": curvature, "radius_m": radius_from_curvature(curvature), "offset_m": offset,
            "lane_width_m": 3.7, "confidence": 1.0, "rows": ROWS,
            "left_x": [None if row < 470 else 580 - (row - 460) * 1.5 for row in ROWS],
            "right_x": [700 + (row - 460) * 1.5 for row in ROWS],
        })
    return out


def telemetry_from(truth: list[dict], step: int = 10) -> list[dict]:
    """The truth as a tracker would report it: every `step` rows."""
    out = []
    for record in copy.deepcopy(truth):
        keep = [i for i, row in enumerate(record["rows"]) if (row - 460) % step == 0]
        for key in ("rows", "left_x", "right_x"):
            record[key] = [record[key][i] for i in keep]
        record["source"] = "track"
        out.append(record)
    return out


def test_truth_as_telemetry_scores_perfectly():
    truth = truth_records()
    report = evaluate(truth, truth)
    assert report.detection_rate == 1.0 and report.tusimple_accuracy == 1.0
    for lane in ("left", "right"):
        assert report.x_error_px[lane]["near"].median == 0 and report.x_error_px[lane]["far"].p95 == 0
        assert report.tusimple_lanes[lane].false_negative_rate == 0
        assert report.tusimple_lanes[lane].false_positive_rate == 0
    assert report.curvature_error_1pm.p95 == 0 and report.offset_error_m.p95 == 0
    assert report.radius_rel_error.median == 0 and report.curvature_sign_agreement == 1.0
    assert report.offset_jitter_m == 0 and report.failures() == []
    text = format_report(report)
    assert "all met" in text and "0 wheel crossings, 0 false" in text and "[" not in text


def test_perturbed_telemetry_scores_worse_by_the_right_amount():
    truth = truth_records()
    telemetry = telemetry_from(truth)
    for record in telemetry:
        record["left_x"] = [None if x is None else x + 3.0 for x in record["left_x"]]
        record["right_x"] = [x + 30.0 if row < 600 else x for row, x in zip(record["rows"], record["right_x"])]
        record["offset_m"] += 0.05 if record["frame"] % 2 else -0.05
        record["curvature_1pm"] = -1 / 1000
        record["radius_m"] = 1000.0
        record["lane_width_m"] = 3.5
    report = evaluate(truth, telemetry)
    left, right = report.x_error_px["left"], report.x_error_px["right"]
    assert left["near"].median == pytest.approx(3) and left["far"].median == pytest.approx(3)
    assert right["near"].median == pytest.approx(0) and right["far"].median == pytest.approx(30)
    # Right lane: rows 460..590 (14 of 26 samples) are 30 px off -> unmatched; left is matched.
    assert report.tusimple_lanes["right"].false_negative_rate == 1.0
    assert report.tusimple_lanes["right"].false_positive_rate == 1.0
    assert report.tusimple_lanes["left"].false_negative_rate == 0.0
    assert report.tusimple_accuracy == pytest.approx((25 + 12) / (25 + 26))
    assert report.offset_error_m.median == pytest.approx(0.05)
    assert report.offset_jitter_m == pytest.approx(0.1)
    assert report.curvature_error_1pm.median == pytest.approx(1 / 800 + 1 / 1000)
    assert report.radius_rel_error.median == pytest.approx(0.25)
    assert report.curvature_sign_agreement == 0.0
    assert report.lane_width_error_m.median == pytest.approx(0.2)
    assert any(f.startswith("tusimple_accuracy") for f in report.failures())


def test_missing_and_undetected_frames_lower_detection_and_count_as_false_negatives():
    truth = truth_records()
    telemetry = telemetry_from(truth)[: FRAMES - 4]
    telemetry[0] = {**telemetry[0], "detected": False, "left_x": [None] * 26, "right_x": [None] * 26}
    report = evaluate(truth, telemetry)
    assert report.detection_rate == pytest.approx((FRAMES - 5) / FRAMES)
    assert report.tusimple_lanes["left"].false_negative_rate == pytest.approx(5 / FRAMES)
    assert report.offset_error_m.count == FRAMES - 5


def test_tusimple_record_marks_missing_points_and_drops_empty_lanes():
    record = telemetry_from(truth_records())[0]
    line = tusimple_record(record, "clip/0001.jpg", 12.3456, [460, 470, 480, 999])
    assert line["lanes"] == [[-2, 565.0, 550.0, -2], [700.0, 715.0, 730.0, -2]]
    assert line["h_samples"] == [460, 470, 480, 999] and line["run_time"] == 12.346
    assert tusimple_record({**record, "detected": False}, "x.jpg", 1.0, [460])["lanes"] == []


def _args(**kw) -> argparse.Namespace:
    defaults = {"video": None, "truth": None, "telemetry": None, "json": None, "config": None, "overrides": []}
    return argparse.Namespace(**{**defaults, **kw})


def test_eval_command_prints_and_writes_json(tmp_path, capsys):
    truth = tmp_path / "gt.jsonl"
    truth.write_text("".join(json.dumps(r) + "\n" for r in truth_records()))
    out = tmp_path / "report.json"
    assert eval_cmd.run(_args(truth=truth, telemetry=truth, json=out)) == 0
    assert "TuSimple accuracy" in capsys.readouterr().out
    assert json.loads(out.read_text())["detection_rate"] == 1.0
    with pytest.raises(UserError, match="either"):
        eval_cmd.run(_args(truth=truth))
    with pytest.raises(UserError, match="not found"):
        eval_cmd.run(_args(truth=tmp_path / "missing.jsonl", telemetry=truth))

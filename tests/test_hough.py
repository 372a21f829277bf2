"""The Hough detector (`detector = "hough"`): its pure functions on drawn segments, the telemetry
contract on a generated straight road (curvature 0, radius at the cap, offset and width in
meters), the same results from the prepare workers, and the CLI option."""

from __future__ import annotations

import numpy as np
import pytest
from lanetrack_cli.cli import main

from lanetrack.config import load_config
from lanetrack.evaluate import evaluate
from lanetrack.hough import side_lines
from lanetrack.loop import track
from lanetrack.measure import MAX_RADIUS_M
from lanetrack.pipeline import Pipeline
from lanetrack.sources import Frame
from lanetrack.synth import render_clip, renderer_for, scenario
from lanetrack.video import VideoInfo, VideoSink

HOUGH = load_config(overrides=["detector=hough"])
SIZE = (640, 360)


def test_side_lines_average_each_side_and_drop_strays():
    # left line x = 0.1 y + 300 (two pieces), right x = -0.05 y + 980, and a stray on the left
    segments = np.array([[300, 0, 336, 360], [348, 480, 372, 720], [980, 0, 962, 360], [150, 100, 160, 700]], float)
    lines = side_lines(segments, vehicle_x=640, bottom=720, spread_px=60)
    assert lines["left"] == pytest.approx([0.1, 300], abs=1e-9)
    assert lines["right"] == pytest.approx([-0.05, 980], abs=1e-9)
    assert side_lines(np.empty((0, 4)), 640, 720, 60) == {"left": None, "right": None}


@pytest.mark.slow
def test_hough_detector_keeps_the_telemetry_contract_on_a_straight_road():
    scene = scenario("easy_straight", size=SIZE, duration_s=2.0)
    renderer = renderer_for(scene, HOUGH)
    pipeline = Pipeline(HOUGH, VideoInfo(*SIZE, scene.fps, scene.frame_count))
    truth, telemetry = [], []
    for index in range(scene.frame_count):
        rendered = renderer.frame(index)
        truth.append(rendered.truth)
        telemetry.append(pipeline.process(Frame(index, index / scene.fps, rendered.image, 0.0)).record.to_dict())
    measured = [r for r in telemetry if r["source"] == "hough"]
    assert len(measured) >= 0.85 * len(telemetry)  # the others hold a dashed side over a gap
    assert all(r["curvature_1pm"] == 0 and r["radius_m"] == MAX_RADIUS_M for r in measured)
    report = evaluate(truth, telemetry)
    assert report.detection_rate >= 0.95
    assert report.offset_error_m.median < 0.15  # meters, from the preset's scales
    assert report.lane_width_error_m.median < 0.25
    assert report.tusimple_accuracy > 0.9


@pytest.mark.slow
def test_prepare_workers_give_the_hough_detector_the_same_results(tmp_path):
    video = tmp_path / "straight.mp4"
    render_clip(scenario("easy_straight", size=SIZE, duration_s=0.8), HOUGH, video, tmp_path / "t.jsonl")
    one = [r.record.to_dict() for r in track(video, HOUGH, threads=1)]
    two = [r.record.to_dict() for r in track(video, HOUGH, threads=2)]
    strip = [{k: v for k, v in r.items() if k not in ("timings_ms", "latency_ms")} for r in (*one, *two)]
    assert strip[: len(one)] == strip[len(one):] and any(r["source"] == "hough" for r in one)


@pytest.mark.slow
def test_process_detector_option_and_the_preset_does_not_fit_warning(tmp_path, capsys):
    straight, wide = tmp_path / "straight.mp4", tmp_path / "gray.mp4"
    render_clip(scenario("easy_straight", size=SIZE, duration_s=1.0), HOUGH, straight, tmp_path / "s.jsonl")
    telemetry = tmp_path / "hough.jsonl"
    assert main(["process", str(straight), "--detector", "hough", "--quiet", "--telemetry", str(telemetry),
                 "-o", str(tmp_path / "hough.mp4")]) == 0
    out, err = capsys.readouterr()
    assert "lane measured on" in out and '"source":"hough"' in telemetry.read_text()
    # the Udacity calibration, made at 1280x720, was scaled onto this 640x360 video
    assert "udacity_camera.json is for 1280x720 frames and was scaled onto this 640x360 video" in err
    # a video without lane lines: nothing measured, and the way out
    rng = np.random.default_rng(0)
    with VideoSink(wide, VideoInfo(*SIZE, 25.0, 25)) as sink:
        for _ in range(25):
            sink.write(rng.integers(80, 96, (SIZE[1], SIZE[0], 3), dtype=np.uint8))
    assert main(["process", str(wide), "--quiet", "--no-video"]) == 0
    out, err = capsys.readouterr()
    assert "lane measured on 0," in out
    assert "lanes measured on only 0 of 25 frames (0%): the preset 'udacity' may not fit this camera" in err
    assert f"lanetrack setup {wide} -o my_camera.toml" in err

"""The Hough detector (`detector = "hough"`): its pure functions on drawn segments, image lines
carried exactly into the canvas, the telemetry contract on a generated straight road (curvature
0, radius at the cap, offset and width in meters), lanes on a camera the default preset does not
fit, the same results from the prepare workers, and the CLI option."""

from __future__ import annotations

import numpy as np
import pytest
from lanetrack_cli.cli import main

from lanetrack.config import HoughConfig, load_config
from lanetrack.engine.pipeline import Pipeline
from lanetrack.engine.session import track
from lanetrack.frame import Frame
from lanetrack.geometry.birdseye import build_birdseye
from lanetrack.geometry.camera import camera_for
from lanetrack.geometry.measure import MAX_RADIUS_M
from lanetrack.io.video import VideoInfo, VideoSink
from lanetrack.synth.renderer import render_clip, renderer_for
from lanetrack.synth.scenarios import scenario
from lanetrack.tools.evaluate import evaluate
from lanetrack.stages.hough_lines import side_lines
from lanetrack.tracking.hough import canvas_line

HOUGH = load_config(overrides=["detector=hough"])
SIZE = (640, 360)


def test_side_lines_split_by_slope_average_each_side_and_drop_strays():
    # in a 1280x720 image: left line x = -1.2 y + 1150 (two pieces), right x = 1.2 y + 130, a stray
    # parallel to the left line (an adjacent lane's) and one rising to the right in the right half
    segments = np.array([[550, 500, 490, 550], [310, 700, 346, 670], [970, 700, 730, 500],
                         [-100, 567, -40, 517], [900, 600, 1000, 500]], float)
    lines = side_lines(segments, (1280, 720), HoughConfig(min_length=0.02, spread=0.05))
    assert lines["left"] == pytest.approx([-1.2, 1150], abs=1e-9)
    assert lines["right"] == pytest.approx([1.2, 130], abs=1e-9)
    assert side_lines(np.empty((0, 4)), (1280, 720), HoughConfig()) == {"left": None, "right": None}
    # last frame's lines: segments far from them are strays, even the only ones
    near = {"left": np.array([-1.2, 1150.0]), "right": np.array([1.2, 300.0])}
    lines = side_lines(segments, (1280, 720), HoughConfig(min_length=0.02, spread=0.05), near)
    assert lines["left"] == pytest.approx([-1.2, 1150], abs=1e-9) and lines["right"] is None
    # one short edge alone (26 px, one of 25 px a stripe's two) is no line
    assert side_lines(np.array([[550, 500, 530, 517]], float), (1280, 720), HoughConfig())["left"] is None


def test_an_image_line_is_carried_into_the_canvas_and_back():
    birdseye = build_birdseye(camera_for(HOUGH, (1280, 720)), HOUGH.perspective)
    line = np.array([-1.2, 1150.0])  # x = b y + c in the input image
    fit = canvas_line(birdseye, line, (450.0, 720.0))
    assert fit is not None and fit[0] == 0
    y = np.linspace(0, 720, 7)
    back = birdseye.canvas_to_input(np.column_stack([fit[1] * y + fit[2], y]))
    # straight in the undistorted image, so within the lens's bending of the input line
    assert back[:, 0] == pytest.approx(line[0] * back[:, 1] + line[1], abs=1.5)


def _run(scene_name: str, configs: list, camera: str = "preset") -> tuple[list, list[list]]:
    """The truth of 2 s of a scene at SIZE and each config's telemetry on the same frames."""
    scene = scenario(scene_name, size=SIZE, duration_s=2.0)
    renderer = renderer_for(scene, configs[0], camera=camera)
    pipelines = [Pipeline(config, VideoInfo(*SIZE, scene.fps, scene.frame_count)) for config in configs]
    truth, telemetry = [], [[] for _ in configs]
    for index in range(scene.frame_count):
        rendered = renderer.frame(index)
        truth.append(rendered.truth)
        frame = Frame(index, index / scene.fps, rendered.image, 0.0)
        for pipeline, records in zip(pipelines, telemetry):
            records.append(pipeline.process(frame).record.to_dict())
    return truth, telemetry


@pytest.mark.slow
def test_hough_detector_keeps_the_telemetry_contract_on_a_straight_road():
    truth, (telemetry,) = _run("easy_straight", [HOUGH])
    measured = [r for r in telemetry if r["source"] == "hough"]
    assert len(measured) >= 0.85 * len(telemetry)  # the others hold a dashed side over a gap
    assert all(r["curvature_1pm"] == 0 and r["radius_m"] == MAX_RADIUS_M for r in measured)
    report = evaluate(truth, telemetry)
    assert report.detection_rate >= 0.95
    assert report.offset_error_m.median < 0.15  # meters, from the preset's scales
    assert report.lane_width_error_m.median < 0.25
    assert report.tusimple_accuracy > 0.9


@pytest.mark.slow
def test_lanes_on_a_camera_the_default_preset_does_not_fit():
    # the wide camera: another focal length, lens, height, pitch and yaw than the preset's
    truth, (telemetry, tracked) = _run("gentle_curves", [HOUGH, load_config()], camera="wide")
    assert sum(r["source"] == "hough" for r in telemetry) >= 0.95 * len(telemetry)
    report = evaluate(truth, telemetry)
    assert report.detection_rate >= 0.95
    # on the markings in the image (within a few pixels near the car: straight lines on curves)
    assert all(report.x_error_px[side][field].median < 4 for side in ("left", "right") for field in ("near", "far"))
    # where the tracker, through the same preset's bird's-eye view, does not find them
    tracker = evaluate(truth, tracked)
    assert max(tracker.x_error_px[side]["near"].median for side in ("left", "right")) > 10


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

"""`lanetrack setup` end to end: a clip of the synthetic wide camera (exact ground truth) gets a
preset that `process` uses as it is, with and without the camera's calibration; bad videos get a
one-line error and no files; the preset reads back through `config show` unchanged."""

from __future__ import annotations

import json

import numpy as np
import pytest
from lanetrack_cli.cli import main

from lanetrack.config import config_to_toml, load_config
from lanetrack.engine.session import track
from lanetrack.geometry.birdseye import build_birdseye, road_pose
from lanetrack.geometry.camera import CameraModel
from lanetrack.io.video import VideoInfo, VideoSink
from lanetrack.outputs.telemetry import read_records
from lanetrack.synth.renderer import render_clip
from lanetrack.synth.rig import CAMERAS
from lanetrack.synth.scenarios import scenario
from lanetrack.tools.evaluate import evaluate

SIZE = (640, 360)


@pytest.fixture(scope="module")
def wide_clip(tmp_path_factory):
    """4 s of gentle curves by the wide camera, with its calibration beside it."""
    folder = tmp_path_factory.mktemp("wide")
    video = folder / "wide.mp4"
    scene = scenario("gentle_curves", size=SIZE, duration_s=4.0, vehicles=2)
    render_clip(scene, load_config(), video, folder / "wide.truth.jsonl", camera="wide")
    lens = folder / "wide.camera.json"  # as `lanetrack synth --camera wide` writes it
    lens.write_text(json.dumps(CAMERAS["wide"].model().to_dict()))
    return video, folder / "wide.truth.jsonl", lens


def _score(video, truth, preset):
    telemetry = [result.record.to_dict() for result in track(video, load_config(preset))]
    return evaluate(read_records(truth), telemetry)


@pytest.mark.slow
@pytest.mark.parametrize("calibrated", [False, True], ids=["uncalibrated", "calibrated"])
def test_setup_then_process_meets_the_targets_on_a_new_camera(wide_clip, tmp_path, capsys, calibrated):
    video, truth, lens = wide_clip
    preset, preview = tmp_path / "wide.toml", tmp_path / "wide.preview.png"
    args = ["setup", str(video), "-o", str(preset), "--quiet"] + (["--calibration", str(lens)] if calibrated else [])
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "vanishing point" in out and "confidence" in out and preview.stat().st_size > 10_000
    assert ("derived from the calibration" if calibrated else "estimated from the dashed line") in out
    report = _score(video, truth, preset)
    assert report.detection_rate >= 0.99
    assert report.tusimple_accuracy >= 0.95
    assert report.offset_error_m.median <= 0.10
    assert report.lane_width_error_m.median <= 0.15
    if calibrated:
        # The quad is a true rectangle on the road: the pose it implies through the real lens is
        # the camera's mount. (The radius target needs the full clip's steady curves, minutes
        # of rendering; the closing notes give that run.)
        camera = CameraModel.load(lens).scaled_to(SIZE)
        birdseye = build_birdseye(camera, load_config(preset).perspective)
        pose = road_pose(camera, birdseye.canvas_from_undistorted, birdseye.xm_per_px, birdseye.ym_per_px)
        assert pose.height_m == pytest.approx(CAMERAS["wide"].height_m, rel=0.03)
        assert pose.pitch_deg == pytest.approx(CAMERAS["wide"].pitch_deg, abs=0.2)
        assert pose.skew_deg < 0.5


@pytest.mark.slow
def test_preset_round_trips_through_config_show(wide_clip, tmp_path, capsys):
    video, _, lens = wide_clip
    preset = tmp_path / "cam" / "mine.toml"
    assert main(["setup", str(video), "-o", str(preset), "--calibration", str(lens), "--quiet"]) == 0
    text = preset.read_text()
    assert text.startswith("# Preset written by `lanetrack setup`") and "calibration = \"../" in text
    capsys.readouterr()
    assert main(["config", "show", "--config", str(preset)]) == 0
    shown = tmp_path / "cam" / "shown.toml"
    shown.write_text(capsys.readouterr().out)
    assert load_config(shown) == load_config(preset)
    assert load_config(preset).camera.calibration == lens.resolve()
    assert config_to_toml(load_config(shown)) == config_to_toml(load_config(preset))


def _write_video(path, frames, fps=25.0):
    h, w = frames[0].shape[:2]
    with VideoSink(path, VideoInfo(w, h, fps, len(frames))) as sink:
        for frame in frames:
            sink.write(frame)


def _still(tmp_path):
    import cv2

    path = tmp_path / "still.png"
    cv2.imwrite(str(path), np.full((360, 640, 3), 90, np.uint8))
    return path


def _one_frame(tmp_path):
    path = tmp_path / "one.mp4"
    _write_video(path, [np.full((360, 640, 3), 90, np.uint8)])
    return path


def _no_lines(tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / "gray.mp4"
    _write_video(path, [rng.integers(80, 96, (360, 640, 3), dtype=np.uint8) for _ in range(30)])
    return path


@pytest.mark.parametrize(("make", "message"), [
    (_still, "need at least 8 frames"),
    (_one_frame, "(a still image?)"),
    (_no_lines, "no lane lines found"),
])
def test_a_video_that_cannot_be_set_up_is_a_one_line_error(tmp_path, capsys, make, message):
    video = make(tmp_path)
    preset = tmp_path / "out.toml"
    assert main(["setup", str(video), "-o", str(preset), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "cannot set up this camera" in err
    assert not preset.exists() and not (tmp_path / "out.preview.png").exists()


def test_bad_options_are_one_line_errors(tmp_path, capsys):
    video = _one_frame(tmp_path)  # options are checked before the video is read
    assert main(["setup", str(video), "-o", str(tmp_path / "p.json")]) == 1
    assert "a preset is a .toml file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["setup", str(video), "-o", str(tmp_path / "p.toml"), "--lane-width", "-3"])
    assert "--lane-width" in capsys.readouterr().err
    existing = tmp_path / "there.toml"
    existing.write_text("")
    assert main(["setup", str(video), "-o", str(existing)]) == 1
    assert "--overwrite" in capsys.readouterr().err

"""`process` on a V4L2 camera through the bundled ffmpeg's real v4l2 demuxer. The machine has no
camera, so tests/support/fake_v4l2.c, built here and preloaded into ffmpeg, answers the V4L2 ioctls on one
path as a webcam driver does: YUYV or Motion-JPEG frames of a generated road on the sensor's clock, the one mode
it has offered for any mode asked, and an unplug on demand."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import uuid
from itertools import pairwise
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest
from lanetrack_cli.cli import main
from lanetrack_cli.commands.source_options import input_label

from lanetrack.config import CONFIG_DIR, load_config
from lanetrack.outputs.rerun_sink import LATENCY
from lanetrack.outputs.telemetry import read_records
from lanetrack.synth.renderer import renderer_for
from lanetrack.synth.scenarios import scenario
from tests.support.live import REALTIME_LINE, gaps
from tests.support.paths import FAKE_V4L2_SOURCE
from tests.support.rerun_recording import read_entity
from tests.support.runs import frame_count

pytestmark = [pytest.mark.slow, pytest.mark.realtime]  # a camera in real time

DEVICE_DIR = Path("/dev/shm")  # a path under /dev/ (a camera to lanetrack) that a test may create
CAMERA_SIZE = (320, 180)
CAMERA_FPS = 25
CAMERA_FRAMES = 50  # played in a loop, as a camera never ends
START_GAP_FRAMES = 6  # the longest gap `live` may leave at a start: 0.24 s at 25 fps


@pytest.fixture(scope="module")
def driver(tmp_path_factory) -> Path:
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        pytest.skip("needs a C compiler (cc) to build the test camera's driver")
    if not DEVICE_DIR.is_dir():
        pytest.skip(f"needs {DEVICE_DIR} for the test camera's device path")
    library = tmp_path_factory.mktemp("driver") / "fake_v4l2.so"
    subprocess.run([compiler, "-shared", "-fPIC", "-O2", "-o", str(library), str(FAKE_V4L2_SOURCE), "-ldl"], check=True)
    return library


@pytest.fixture(scope="module")
def sensor_frames(tmp_path_factory) -> Path:
    """The camera's frames: a straight generated road, as raw YUYV (the bundled ffmpeg converts)."""
    scene = scenario("easy_straight", size=CAMERA_SIZE, duration_s=CAMERA_FRAMES / CAMERA_FPS)
    renderer = renderer_for(scene, load_config(CONFIG_DIR / "udacity.toml"))
    bgr = np.stack([renderer.frame(index).image for index in range(CAMERA_FRAMES)])
    path = tmp_path_factory.mktemp("sensor") / "frames.yuyv"
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-f", "rawvideo", "-pix_fmt", "bgr24",
                    "-s", "{}x{}".format(*CAMERA_SIZE), "-i", "pipe:0", "-f", "rawvideo", "-pix_fmt", "yuyv422",
                    str(path)], input=bgr.tobytes(), check=True)
    return path


@pytest.fixture(scope="module")
def sensor_jpegs(sensor_frames) -> Path:
    """The same frames as a Motion-JPEG camera gives them: JPEGs one after another."""
    path = sensor_frames.with_suffix(".mjpeg")
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-f", "rawvideo", "-pix_fmt", "yuyv422",
                    "-s", "{}x{}".format(*CAMERA_SIZE), "-i", str(sensor_frames), "-f", "mjpeg", "-q:v", "3",
                    str(path)], check=True)
    return path


@pytest.fixture
def camera(driver, sensor_frames, monkeypatch):
    """A camera's device path (ffmpeg, a child of this process, inherits the preload)."""
    device = DEVICE_DIR / f"lanetrack-test-camera-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    device.touch()
    for name, value in {"LD_PRELOAD": driver, "FAKE_V4L2_DEVICE": device, "FAKE_V4L2_FRAMES": sensor_frames,
                        "FAKE_V4L2_SIZE": "{}x{}".format(*CAMERA_SIZE), "FAKE_V4L2_FPS": CAMERA_FPS}.items():
        monkeypatch.setenv(name, str(value))
    yield device
    device.unlink(missing_ok=True)


def test_a_camera_is_tracked_in_real_time_with_every_frame_timed(camera, tmp_path, capsys):
    video, telemetry = tmp_path / "camera.mp4", tmp_path / "camera.jsonl"
    code = main(["process", str(camera), "--input-format", "yuyv422", "--size", "320x180", "--fps", "25",
                 "--frames", "40", "-o", str(video), "--telemetry", str(telemetry), "--quiet"])
    captured = capsys.readouterr()
    assert code == 0 and "not the" not in captured.err  # the mode asked is the camera's
    records = read_records(telemetry)
    processed, dropped, *_ = REALTIME_LINE.search(captured.out).groups()
    assert int(processed) == len(records) == frame_count(video) == 40
    assert int(dropped) == gaps([r["frame"] for r in records])
    assert all(r["latency_ms"] > 0 for r in records)
    measured = sum(r["source"] in ("sliding_window", "look_ahead") for r in records)
    assert measured >= 36  # the road is found on the camera's frames, not only predicted


def test_an_unplugged_camera_ends_the_run_with_what_arrived_written(camera, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FAKE_V4L2_UNPLUG_AFTER", "30")
    video, telemetry = tmp_path / "camera.mp4", tmp_path / "camera.jsonl"
    code = main(["process", str(camera), "--reconnect", "1", "-o", str(video), "--telemetry", str(telemetry),
                 "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and not camera.exists()
    assert f"reconnect 1/1 failed: cannot open {camera}: No such file or directory" in err
    assert err.splitlines()[-1] == ("lanetrack process: error: camera ended at frame 30 and did not come back"
                                    " (1 reconnect attempt failed)")
    records = read_records(telemetry)
    assert len(records) == frame_count(video) and records[-1]["frame"] == 29


def test_a_format_the_camera_lacks_is_one_line_naming_what_it_offers(camera, tmp_path, capsys):
    assert main(["process", str(camera), "--input-format", "mjpeg", "--no-video"]) == 1
    err = capsys.readouterr().err
    assert err == (f"lanetrack process: error: cannot open {camera}: the camera does not offer --input-format mjpeg"
                   " (it offers yuyv422 at 320x180)\n")


def test_a_mode_the_camera_lacks_is_said_and_the_camera_runs_in_its_own(camera, tmp_path, capsys):
    telemetry = tmp_path / "camera.jsonl"
    code = main(["process", str(camera), "--size", "1280x720", "--fps", "30", "--frames", "5", "--no-video",
                 "--telemetry", str(telemetry), "--quiet"])
    notice = "the camera gives yuyv422 320x180 at 25 fps, not the 1280x720 at 30 fps asked"
    assert code == 0 and f"{camera}: {notice}" in capsys.readouterr().err
    records = read_records(telemetry)
    assert len(records) == 5 and notice in records[0]["events"]


def test_live_is_ready_before_the_camera_opens_so_its_first_frames_are_not_dropped(camera, tmp_path):
    # the one-time costs (rerun-sdk's import above all: a second or more) come before the camera
    # starts to deliver: paid after, they would drop its first frames
    # (its own process: this one has imported rerun-sdk already)
    recording = tmp_path / "camera.rrd"
    run = subprocess.run([sys.executable, "-m", "lanetrack_cli", "live", str(camera), "--frames", "15", "--save",
                          str(recording)], capture_output=True, text=True)
    assert run.returncode == 0 and "15 frames processed" in run.stdout
    frames = read_entity(recording, f"/{LATENCY}")["frame"]
    # paid after the camera opened, the import dropped 13-18 frames in one gap; a loaded machine
    # may drop one here and there, never a gap that long
    assert frames[0] == 0 and max(b - a for a, b in pairwise(frames)) <= START_GAP_FRAMES


def test_setup_samples_a_camera_over_its_duration_into_a_preset_that_tracks_it(camera, tmp_path, capsys):
    preset, telemetry = tmp_path / "camera.toml", tmp_path / "camera.jsonl"
    assert main(["setup", str(camera), "-o", str(preset), "--duration", "2", "--quiet"]) == 0
    out = capsys.readouterr().out
    sampled, seen = map(int, re.search(r"320x180, (\d+) frames sampled of (\d+)", out).groups())
    assert sampled == 60 and 45 <= seen <= 60 + 3  # one frame each 1/30 of the 2 s, from a 25 fps camera
    assert f"next: lanetrack process {camera} --config {preset}" in out
    assert main(["process", str(camera), "--config", str(preset), "--frames", "25", "--no-video",
                 "--telemetry", str(telemetry), "--quiet"]) == 0
    records = read_records(telemetry)
    assert all(3.2 < r["lane_width_m"] < 4.2 for r in records if r["lane_width_m"] is not None)
    assert sum(r["lane_width_m"] is not None for r in records) >= 20


def test_setup_of_a_camera_unplugged_before_enough_frames_is_one_line(camera, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FAKE_V4L2_UNPLUG_AFTER", "10")
    assert main(["setup", str(camera), "-o", str(tmp_path / "camera.toml"), "--reconnect", "0", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert re.fullmatch(f"lanetrack setup: error: {input_label(str(camera))}: the source ended after [0-9] of the 60"
                        f" frames to sample\n", err)
    assert not list(tmp_path.iterdir())


def test_a_motion_jpeg_camera_is_decoded_and_a_raw_format_it_lacks_is_replaced_and_said(
        camera, sensor_jpegs, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FAKE_V4L2_FORMAT", "mjpeg")
    monkeypatch.setenv("FAKE_V4L2_FRAMES", str(sensor_jpegs))
    telemetry = tmp_path / "camera.jsonl"
    assert main(["process", str(camera), "--input-format", "mjpeg", "--frames", "25", "--no-video",
                 "--telemetry", str(telemetry), "--quiet"]) == 0
    assert "the camera gives" not in capsys.readouterr().err
    records = read_records(telemetry)
    assert len(records) == 25 and sum(r["source"] in ("sliding_window", "look_ahead") for r in records) >= 20
    # asked for raw frames it lacks, ffmpeg takes the Motion-JPEG it has
    assert main(["process", str(camera), "--input-format", "yuyv422", "--frames", "5", "--no-video", "--quiet"]) == 0
    assert "the camera gives mjpeg 320x180 at 25 fps, not the yuyv422 asked" in capsys.readouterr().err

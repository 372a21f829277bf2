"""The live-source reader before any stream: kinds of source, the ffmpeg command that opens a
camera, and the one-line errors of a source that cannot open."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from lanetrack.sources.live import (
    LiveSource,
    SourceKind,
    SourceOptions,
    StreamError,
    ffmpeg_input_args,
    is_realtime,
    source_kind,
)
from tests.support.streams import free_port

FAST = SourceOptions(connect_timeout_s=2.0, reconnect=1)


def test_kinds_of_source():
    assert source_kind("-") is SourceKind.STDIN
    assert source_kind("rtsp://cam.local/stream") is SourceKind.URL
    assert source_kind("/dev/video0") is SourceKind.DEVICE
    assert source_kind("clips/drive.mp4") is SourceKind.FILE


def test_real_time_by_default_for_streams_and_cameras_only():
    default, asked = SourceOptions(), SourceOptions(realtime=True)
    assert [is_realtime(spec, default) for spec in ("rtsp://cam/1", "/dev/video0", "-", "drive.mp4")] == [
        True, True, False, False]  # a pipe into stdin gives every frame unless it is live (--realtime)
    assert is_realtime("-", asked) and not is_realtime("rtsp://cam/1", SourceOptions(realtime=False))


def test_camera_options_are_handed_to_ffmpeg():
    # no camera here: what is checked is the command that opens one
    options = SourceOptions(input_format="mjpeg", size=(1280, 720), fps=30)
    assert ffmpeg_input_args("/dev/video0", SourceKind.DEVICE, options) == [
        "-f", "v4l2", "-input_format", "mjpeg", "-video_size", "1280x720", "-framerate", "30", "-i", "/dev/video0"]


@pytest.mark.parametrize("make_url, message", [
    (lambda port: f"tcp://127.0.0.1:{port}", "Connection refused"),
    (lambda port: f"nosuch://127.0.0.1:{port}", "unknown scheme nosuch:// (the bundled ffmpeg reads "),
])
def test_cannot_open_is_one_line_at_once(make_url, message):
    started = time.perf_counter()
    with pytest.raises(StreamError, match="cannot open") as error:
        LiveSource(make_url(free_port()), FAST)
    assert message in str(error.value) and "\n" not in str(error.value)
    assert time.perf_counter() - started < FAST.connect_timeout_s


def test_missing_camera_and_camera_options_elsewhere():
    cameras = sorted(map(str, Path("/dev").glob("video*")))  # the machine's own: none on most test machines
    named = f"cameras here: {', '.join(cameras)}" if cameras else "no camera here"
    with pytest.raises(StreamError, match=re.escape(f"camera not found: /dev/video99 ({named})")):
        LiveSource("/dev/video99")
    with pytest.raises(StreamError, match=r"--size applies to a camera \(/dev/videoN\), not to tcp://"):
        LiveSource("tcp://127.0.0.1:9", SourceOptions(size=(640, 480)))

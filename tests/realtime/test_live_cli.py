"""`process`, `live` and `lanetrack.track` on live sources: real ffmpeg streams on 127.0.0.1, stdin
and files in real time; drops, latency, stream loss and one-line errors end to end."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
import time
from itertools import pairwise

import imageio_ffmpeg
import pytest
from lanetrack_cli.cli import main

import lanetrack
from lanetrack.outputs.rerun_sink import LATENCY
from lanetrack.outputs.telemetry import read_records
from lanetrack.sources.ffmpeg_input import SourceOptions, StreamError
from tests.support.live import REALTIME_LINE, gaps
from tests.support.paths import PROJECT_ROOT
from tests.support.rerun_recording import read_entity
from tests.support.runs import frame_count, when_written
from tests.support.streams import free_port, pattern_input, publisher

pytestmark = [pytest.mark.slow, pytest.mark.realtime]  # real streams through ffmpeg, in real time

SIZE = "320x180"  # the presets' 16:9, small enough to be quick


def test_stream_no_video_counts_drops_as_the_gaps_and_times_every_frame(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the default output folder would be out/ here
    telemetry = tmp_path / "stream.jsonl"
    # published as fast as ffmpeg goes: far faster than the pipeline, so most frames are dropped
    with publisher(pattern_input(SIZE, seconds=4), rate=None) as (url, _):
        code = main(["process", url, "--no-video", "--telemetry", str(telemetry), "--quiet", "--reconnect", "0"])
    out = capsys.readouterr().out
    assert code == 0 and not (tmp_path / "out").exists()
    records = read_records(telemetry)
    frames = [r["frame"] for r in records]
    processed, dropped, p50, p95, worst = REALTIME_LINE.search(out).groups()
    assert int(processed) == len(records) and int(dropped) == gaps(frames) > 0
    assert int(processed) + int(dropped) == 100  # every frame sent was either processed or dropped
    assert frames == sorted(set(frames))
    latencies = [r["latency_ms"] for r in records]
    assert all(ms > 0 for ms in latencies) and max(latencies) == pytest.approx(float(worst), abs=0.06)
    assert float(p50) <= float(p95) <= float(worst)
    for before, after in pairwise([{"frame": -1}, *records]):  # the frame after a gap says so
        gap = after["frame"] - before["frame"] - 1
        assert (f"{gap} frame{'s' * (gap > 1)} dropped" in after["events"]) == (gap > 0)


def test_killed_publisher_leaves_a_playable_video_and_the_telemetry_of_what_arrived(tmp_path, capsys):
    video, telemetry = tmp_path / "stream.mp4", tmp_path / "stream.jsonl"
    with publisher(pattern_input(SIZE, seconds=30)) as (url, process):
        threading.Timer(1.5, process.kill).start()
        started = time.perf_counter()
        code = main(["process", url, "-o", str(video), "--telemetry", str(telemetry), "--quiet",
                     "--reconnect", "2", "--connect-timeout", "1"])
        took = time.perf_counter() - started
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    # over TCP a killed publisher closes its stream as a finished one does: it is lost because it
    # was to be reconnected (--reconnect 2) and did not come back
    assert code == 1
    assert took < 1.5 + 0.5 + 1.0 + 2 * 1.0 + 3.0  # kill, the two backoffs, two connect attempts, start-up
    records = read_records(telemetry)
    assert 10 < len(records) == frame_count(video)  # the MP4 is finished (playable) and holds every record's frame
    processed, dropped, *_ = REALTIME_LINE.search(captured.out).groups()
    arrived = int(re.search(r"stream ended at frame (\d+)", err[0]).group(1))
    assert int(processed) == len(records) and int(processed) + int(dropped) == arrived  # each one written or counted
    assert any("reconnect 2/2 failed: cannot open" in line for line in err)
    assert re.fullmatch(r"lanetrack process: error: stream ended at frame \d+ and did not come back"
                        r" \(2 reconnect attempts failed\)", err[-1])


def test_silent_stream_is_lost_with_everything_written_and_exit_1(tmp_path, capsys):
    video, telemetry = tmp_path / "stream.mp4", tmp_path / "stream.jsonl"
    with publisher(pattern_input(SIZE, seconds=30)) as (url, process):
        # the publisher goes silent once frames have reached the telemetry (not after a fixed
        # time, which a loaded machine may spend starting up)
        threading.Thread(target=when_written, args=(telemetry, process.send_signal, signal.SIGSTOP),
                         daemon=True).start()
        code = main(["process", url, "-o", str(video), "--telemetry", str(telemetry), "--quiet",
                     "--reconnect", "1", "--connect-timeout", "1"])
        process.send_signal(signal.SIGCONT)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert err[-1] == "lanetrack process: error: stream stopped: no frame for 1 s (1 reconnect attempt failed)"
    assert len(read_records(telemetry)) == frame_count(video) > 10


def test_stdin_every_frame_without_real_time(tmp_path):
    telemetry = tmp_path / "stdin.jsonl"
    stream = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", *pattern_input(SIZE, seconds=1),
                             "-f", "mpegts", "-"], capture_output=True, check=True).stdout
    done = subprocess.run([sys.executable, "-m", "lanetrack_cli", "process", "-", "--no-realtime", "--no-video",
                           "--telemetry", str(telemetry), "--quiet"], input=stream, capture_output=True,
                          cwd=PROJECT_ROOT, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert [r["frame"] for r in read_records(telemetry)] == list(range(25))


def test_file_in_real_time_is_paced_and_timed(tmp_path, capsys):
    clip, telemetry = tmp_path / "clip.mp4", tmp_path / "clip.jsonl"
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", *pattern_input(SIZE, seconds=2), str(clip)],
                   check=True)
    started = time.perf_counter()
    assert main(["process", str(clip), "--realtime", "--no-video", "--telemetry", str(telemetry), "--quiet"]) == 0
    assert time.perf_counter() - started > 2.0 - 0.5  # ffmpeg sends the first half second at once
    processed, dropped, *_ = REALTIME_LINE.search(capsys.readouterr().out).groups()
    records = read_records(telemetry)
    assert int(processed) == len(records) and int(processed) + int(dropped) == 50
    assert all(r["latency_ms"] is not None for r in records)


def test_live_plots_the_latency_with_its_running_percentiles(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    recording = tmp_path / "stream.rrd"
    with publisher(pattern_input(SIZE, seconds=1), rate=2) as (url, _):
        assert main(["live", url, "--save", str(recording), "--reconnect", "0"]) == 0
    processed = int(REALTIME_LINE.search(capsys.readouterr().out).group(1))
    series = read_entity(recording, f"/{LATENCY}")
    assert len(series["frame"]) == processed
    for latency, p50, p95, worst in series["Scalars:scalars"]:
        assert 0 < latency <= worst and p50 <= p95 <= worst


@pytest.mark.parametrize("argv, message", [
    (["process", "tcp://127.0.0.1:{port}"], "error: cannot open tcp://127.0.0.1:{port}: Connection refused"),
    (["live", "foo://127.0.0.1:{port}", "--save", "x.rrd"], "error: cannot open foo://127.0.0.1:{port}: unknown scheme"),
    (["process", "/dev/video99"], "error: camera not found: /dev/video99"),
    (["process", "/dev/null"], "error: cannot open /dev/null: not a V4L2 camera"),
    (["process", "--no-video", "-o", "x.mp4"], "error: --no-video writes no MP4"),
    (["live", "--fast", "--realtime", "--save", "x.rrd"], "error: --fast plays a file as fast as it can"),
])
def test_bad_live_input_is_one_line_at_once(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    port = free_port()
    started = time.perf_counter()
    assert main([arg.format(port=port) for arg in argv]) == 1
    err = capsys.readouterr().err
    assert message.format(port=port) in err and err.count("\n") == 1
    assert time.perf_counter() - started < SourceOptions().connect_timeout_s
    assert not list(tmp_path.iterdir())


def test_track_reads_a_stream_and_raises_when_it_is_lost():
    with publisher(pattern_input(SIZE, seconds=1), rate=4) as (url, _):
        results = list(lanetrack.track(url, source_options=SourceOptions(realtime=False, reconnect=0)))
    assert [r.index for r in results] == list(range(25)) and all(r.latency_ms is not None for r in results)
    with publisher(pattern_input(SIZE, seconds=30)) as (url, process):
        with pytest.raises(StreamError, match="no frame for 1 s"):
            for result in lanetrack.track(url, source_options=SourceOptions(connect_timeout_s=1, reconnect=0)):
                if result.index == 0:  # silenced once it is open, whatever the start-up took
                    process.send_signal(signal.SIGSTOP)
        process.send_signal(signal.SIGCONT)

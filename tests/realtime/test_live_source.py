"""The live-source reader on real ffmpeg streams over 127.0.0.1: real-time dropping, reconnects,
stream loss and bounded one-line errors (those found before any stream: tests/unit/sources/)."""

from __future__ import annotations

import signal
import socket
import subprocess
import threading
import time
from itertools import pairwise

import imageio_ffmpeg
import numpy as np
import pytest

from lanetrack.sources import live as live_source
from lanetrack.sources.ffmpeg_input import (
    SourceOptions,
    StreamError,
)
from lanetrack.sources.live import FIRST_BACKOFF_S, LiveSource
from tests.support.streams import free_port, pattern_input, publisher

pytestmark = [pytest.mark.slow, pytest.mark.realtime]  # real streams through ffmpeg, in real time

FAST = SourceOptions(connect_timeout_s=2.0, reconnect=1)


def read_all(source: LiveSource, seconds_per_frame: float = 0.0, waits: list[float] | None = None) -> list:
    """Every frame of `source`, spending `seconds_per_frame` on each; `waits` gets how long each
    had waited in the reader when it was taken."""
    frames = []
    for frame in source:
        if waits is not None:
            waits.append(time.perf_counter() - frame.arrival_s)
        frames.append(frame)
        time.sleep(seconds_per_frame)
    return frames


def test_every_frame_when_not_in_real_time():
    # published at 4x, read by a consumer slower than that: without real time the reader waits
    with publisher(pattern_input(seconds=2), rate=4) as (url, _), \
            LiveSource(url, FAST.model_copy(update={"realtime": False, "reconnect": 0})) as source:
        assert (source.info.width, source.info.height, source.info.fps) == (160, 96, 25.0)
        frames = read_all(source, 0.02)
    assert [f.index for f in frames] == list(range(50))
    assert source.dropped == 0 and source.lost is None  # not to be reconnected: its end is an end
    assert frames[10].time_s == pytest.approx(0.4)
    assert frames[0].image.shape == (96, 160, 3) and not frames[0].image.flags.writeable
    # testsrc's frames differ (its counter moves), so these are 50 distinct frames, in order
    assert not np.array_equal(frames[0].image, frames[25].image)


def test_real_time_drops_what_the_consumer_cannot_take_and_counts_it():
    with publisher(pattern_input(seconds=4), rate=2) as (url, _), LiveSource(url, FAST) as source:  # 50 frames/s
        assert source.realtime  # the default for a URL
        waits: list[float] = []
        frames = read_all(source, 0.06, waits)  # about 16 frames/s
    indices = [f.index for f in frames]
    gaps = sum(b - a - 1 for a, b in pairwise(indices))
    assert source.received == 100 and source.dropped > 20
    assert gaps + indices[0] == source.dropped and len(frames) + source.dropped == 100
    # the consumer got fresh frames, not a queue: a frame waits at most one frame interval
    # (40 ms) while a newer one is there (a queue would have made them wait up to two seconds),
    # but for the few of the start and the end bursts (up to 0.1 s)
    assert np.median(waits) < 0.04 + 0.01 and max(waits) < 0.5


@pytest.mark.parametrize("burst_wait_s, seconds_per_frame", [(1.0, 0.003), (0.0, 0.05)])
def test_start_burst_is_caught_up_with_not_dropped(burst_wait_s, seconds_per_frame):
    # a whole 12-frame stream sent at once, as a stream's start burst comes: more frames than the
    # steady rule holds (keep_frames, 8), for a consumer that keeps up on average
    options = SourceOptions(reconnect=0, burst_wait_s=burst_wait_s)
    with publisher(pattern_input(seconds=0.48), rate=None) as (url, _), LiveSource(url, options) as source:
        frames = read_all(source, seconds_per_frame)
    if burst_wait_s:
        assert [f.index for f in frames] == list(range(12)) and source.dropped == 0
    else:  # the steady rule from the first frame: the newest 8 at most, a frame interval's wait
        assert source.dropped > 0 and len(frames) + source.dropped == 12


@pytest.mark.parametrize("at_end", [True, False])
def test_the_last_frames_of_a_stream_may_wait_as_in_a_burst(at_end, monkeypatch):
    # a stream's last frames come at once (ffmpeg's decoder hands over what it held): here a whole
    # 8-frame stream, with no start burst, so only the end's rule keeps the frames that wait
    # longer than a frame interval (40 ms) for a consumer taking 8 ms a frame
    monkeypatch.setattr(live_source, "BURST_S", 0.0)
    options = SourceOptions(reconnect=0, burst_wait_s=1.0 if at_end else 0.0)
    with publisher(pattern_input(seconds=0.32), rate=None) as (url, _), LiveSource(url, options) as source:
        frames = read_all(source, 0.008)
    if at_end:
        assert [f.index for f in frames] == list(range(8)) and source.dropped == 0
    else:
        assert source.dropped > 0 and len(frames) + source.dropped == 8


def test_killed_publisher_ends_within_the_reconnect_budget_with_what_arrived():
    options = SourceOptions(connect_timeout_s=1.0, reconnect=2, realtime=False)
    events: list[str] = []
    with publisher(pattern_input(seconds=20)) as (url, process), \
            LiveSource(url, options, on_event=events.append) as source:
        threading.Timer(1.0, process.kill).start()
        started = time.perf_counter()
        frames = read_all(source)
        took = time.perf_counter() - started
    budget = options.connect_timeout_s * (1 + options.reconnect) + FIRST_BACKOFF_S * 3 + 2.0
    assert took < budget
    assert 10 < len(frames) < 100 and [f.index for f in frames] == list(range(len(frames)))
    assert events[0] == f"stream ended at frame {len(frames)}"
    assert [e for e in events if "failed" in e] == [
        f"reconnect {n}/2 failed: cannot open {url}: Connection refused" for n in (1, 2)]
    # it closed as a finished publisher does, but it was to be reconnected and did not come back
    assert source.lost == f"stream ended at frame {len(frames)} and did not come back (2 reconnect attempts failed)"


def test_silent_stream_is_lost_after_the_timeout():
    with publisher(pattern_input(seconds=20)) as (url, process), \
            LiveSource(url, SourceOptions(connect_timeout_s=1.0, reconnect=1)) as source:
        threading.Timer(1.0, process.send_signal, (signal.SIGSTOP,)).start()
        frames = read_all(source)
        process.send_signal(signal.SIGCONT)
    assert frames and source.lost == "stream stopped: no frame for 1 s (1 reconnect attempt failed)"


def test_reconnects_to_a_publisher_that_comes_back():
    port, events = free_port(), []
    with publisher(pattern_input(seconds=1), port, rate=4) as (url, first):
        source = LiveSource(url, SourceOptions(connect_timeout_s=2.0, reconnect=2, realtime=False),
                            on_event=events.append)
        first.wait(10)  # it sent its 25 frames and closed
    with source, publisher(pattern_input(seconds=1), port, rate=4):
        frames = read_all(source)
    assert [f.index for f in frames] == list(range(50))
    assert "reconnected at frame 25" in events


def test_host_that_never_sends_times_out():
    with socket.socket() as server:  # accepts the connection (the kernel does), never sends a byte
        server.bind(("127.0.0.1", 0))
        server.listen()
        url = f"tcp://127.0.0.1:{server.getsockname()[1]}"
        started = time.perf_counter()
        with pytest.raises(StreamError, match=r"no video within 1 s \(--connect-timeout\)"):
            LiveSource(url, SourceOptions(connect_timeout_s=1.0))
        assert time.perf_counter() - started < 2.5


def test_file_in_real_time_is_paced_at_its_frame_rate(tmp_path):
    clip = tmp_path / "clip.mp4"
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", *pattern_input(seconds=1.6),
                    str(clip)], check=True)
    started = time.perf_counter()
    with LiveSource(str(clip), SourceOptions(realtime=True)) as source:
        frames = read_all(source)
    # 40 frames at 25 fps; ffmpeg's -re sends the first half second at once
    assert len(frames) + source.dropped == 40 and time.perf_counter() - started > 1.6 - 0.5 - 0.1

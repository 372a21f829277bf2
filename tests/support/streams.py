"""Real test streams: the bundled ffmpeg publishing MPEG-TS on 127.0.0.1, killed at the end."""

from __future__ import annotations

import socket
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import imageio_ffmpeg

PUBLISHER_START_S = 10.0  # the longest wait for the publisher's listening socket (0.05-0.5 s under load)
PUBLISHER_STOP_S = 5.0


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on (just now)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def listening(port: int) -> bool:
    """Whether a socket listens on 127.0.0.1:port (read from the kernel's table: a test connection
    would be the one client an ffmpeg publisher serves)."""
    with open("/proc/net/tcp") as table:
        return any(fields[1] == f"0100007F:{port:04X}" and fields[3] == "0A"  # TCP_LISTEN
                   for fields in (line.split() for line in table.readlines()[1:]))


def pattern_input(size: str = "160x96", seconds: float = 2.0, fps: int = 25) -> list[str]:
    """ffmpeg input arguments for a generated clip (H.264, a keyframe every 10 frames)."""
    return ["-f", "lavfi", "-i", f"testsrc=size={size}:rate={fps}:duration={seconds}",
            "-c:v", "libx264", "-preset", "ultrafast", "-g", "10", "-pix_fmt", "yuv420p"]


def file_input(path: Path) -> list[str]:
    """ffmpeg input arguments that send a video file's own stream (no re-encoding)."""
    return ["-i", str(path), "-c", "copy"]


@contextmanager
def publisher(source: list[str], port: int | None = None, *,
              rate: float | None = 1.0) -> Iterator[tuple[str, subprocess.Popen]]:
    """Serve `source` as MPEG-TS on tcp://127.0.0.1:port for one reader, at `rate` times its
    frame rate (None: as fast as it goes); yields the URL and the process (for tests that kill or
    stop it)."""
    port = port or free_port()
    pace = [] if rate is None else ["-readrate", f"{rate:g}"]
    command = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-nostdin",
               *pace, *source, "-f", "mpegts", f"tcp://127.0.0.1:{port}?listen=1"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + PUBLISHER_START_S
        while not listening(port):
            if process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the test publisher did not listen on port {port}")
            time.sleep(0.005)
        yield f"tcp://127.0.0.1:{port}", process
    finally:
        process.kill()
        process.wait(PUBLISHER_STOP_S)

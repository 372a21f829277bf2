"""ffmpeg alone on a video, on one thread: the CPU a frame of decoding it to BGR and of a transcode
with the annotated MP4's encoder settings, the yardsticks of what lanetrack adds to a fleet's cost.

The same libraries lanetrack decodes and encodes with (the ffmpeg of imageio-ffmpeg), the output
thrown away: what any tool that reads the video to BGR pixels, or re-encodes it, must spend.
`python -m lanetrack.tools.yardsticks VIDEO [--frames N]` prints both.
"""

from __future__ import annotations

import argparse
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

import imageio_ffmpeg

from lanetrack.config import LanetrackConfig, load_config
from lanetrack.engine.runner import tree_cpu_s
from lanetrack.io.video import probe

ONE_THREAD = ["-threads", "1", "-filter_threads", "1"]


@dataclass(frozen=True)
class Yardsticks:
    """CPU ms a frame of ffmpeg alone on one thread (user + system, the ffmpeg process)."""

    frames: int
    decode_cpu_ms: float  # decode to BGR24, as lanetrack's reader asks for it
    transcode_cpu_ms: float  # decode and encode with the config's codec, preset and crf


def _ffmpeg_cpu_s(path: Path | str, frames: int, output: list[str]) -> float:
    command = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostdin", "-v", "error", *ONE_THREAD,
               "-i", str(path), "-frames:v", str(frames), "-an", *ONE_THREAD, *output]
    started = tree_cpu_s()
    subprocess.run(command, check=True, stdin=subprocess.DEVNULL)
    return tree_cpu_s() - started


def measure_yardsticks(path: Path | str, config: LanetrackConfig, frames: int) -> Yardsticks:
    """Both yardsticks on the first `frames` frames of the video at `path` (which has that many)."""
    out = config.output
    decode_s = _ffmpeg_cpu_s(path, frames, ["-pix_fmt", "bgr24", "-f", "rawvideo", "-y", os.devnull])
    transcode_s = _ffmpeg_cpu_s(path, frames, ["-c:v", out.codec, "-preset", out.preset, "-crf", str(out.crf),
                                               "-pix_fmt", "yuv420p", "-f", "mp4", "-y", os.devnull])
    return Yardsticks(frames=frames, decode_cpu_ms=1e3 * decode_s / frames, transcode_cpu_ms=1e3 * transcode_s / frames)


def main() -> None:
    parser = argparse.ArgumentParser(description="ffmpeg alone on one thread: CPU ms a frame to decode, to transcode")
    parser.add_argument("video")
    parser.add_argument("--frames", type=int, default=10**9, help="the first N frames (default: all)")
    args = parser.parse_args()
    frames = min(args.frames, probe(args.video).frame_count or args.frames)
    sticks = measure_yardsticks(args.video, load_config(), frames)
    print(f"{sticks.frames} frames: decode to BGR {sticks.decode_cpu_ms:.2f} ms a frame,"
          f" transcode ({load_config().output.preset}) {sticks.transcode_cpu_ms:.2f} ms a frame")


if __name__ == "__main__":
    main()

"""`lanetrack setup`: a preset for a new camera from its own video (see lanetrack.setup.camera_setup)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from lanetrack.config import load_config
from lanetrack.geometry.birdseye import build_birdseye
from lanetrack.geometry.camera import CameraModel
from lanetrack.io.files import OutputFile, check_distinct, write_error
from lanetrack.io.video import read_frames
from lanetrack.setup.camera_setup import (
    DEFAULT_DASH_PERIOD_M,
    SAMPLE_FRAMES,
    SetupResult,
    describe,
    measure_setup,
    preset_toml,
    preview_image,
    sample_indices,
)
from lanetrack.setup.road_geometry import RoadGeometryError
from lanetrack.sources.ffmpeg_input import SourceKind, SourceOptions, resolve_stdin, source_kind
from lanetrack.sources.live import LiveSource
from lanetrack.text import counted

from ..errors import UserError
from .source_options import INPUT_HELP, add_live_options, input_file, input_label, source_options

LIVE_SAMPLE_S = 20.0  # long enough to pass dashes and a bend while driving
MIN_LIVE_SAMPLES = SAMPLE_FRAMES // 2  # fewer, and a live source that ended is an error


def _positive(unit: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = 0.0
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be a positive number of {unit}, got {text!r}")
        return value
    return parse


def _point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in pixels, e.g. 640,420, got {text!r}") from None
    return x, y


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "setup", help="write a preset for a new camera from its own video (quad, scales, preview)")
    parser.add_argument("input", type=resolve_stdin, help=f"a video of the camera driving on a marked road: {INPUT_HELP} (a live"
                                      f" source is sampled for --duration seconds while it drives)")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="PRESET.toml", help="preset to write")
    parser.add_argument("--calibration", type=Path, default=None, metavar="FILE",
                        help="the camera's calibration (`lanetrack calibrate`'s JSON, OpenCV YAML/JSON, ROS"
                             " camera_info YAML or K:/D: text): undistorts the frames"
                             " and derives ym_per_px; without it ym_per_px is estimated")
    parser.add_argument("--lane-width", type=_positive("meters"), default=3.7, metavar="M",
                        help="width of the lane in the video, meters (default 3.7)")
    parser.add_argument("--dash-period", type=_positive("meters"), default=DEFAULT_DASH_PERIOD_M, metavar="M",
                        help=f"dash + gap of dashed lane lines, meters (default {DEFAULT_DASH_PERIOD_M:g});"
                             " used for ym_per_px without a calibration")
    parser.add_argument("--vanishing-point", type=_point, default=None, metavar="X,Y",
                        help="where the lane's straight lines meet, in the video's pixels (read it off a frame):"
                             " taken instead of the one setup finds, for a video where it finds none (at night,"
                             " say); check the preview")
    parser.add_argument("--preview", type=Path, default=None, metavar="PREVIEW.png",
                        help="write a picture of what was found (default: PRESET.preview.png)")
    parser.add_argument("--overwrite", action="store_true", help="replace existing output files")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_live_options(parser, realtime_option=False)
    parser.add_argument_group("live sources").add_argument(
        "--duration", type=_positive("seconds"), default=LIVE_SAMPLE_S, metavar="S",
        help=f"seconds of a live source to sample, {SAMPLE_FRAMES} frames spread over them (default {LIVE_SAMPLE_S:g})")
    parser.set_defaults(run=run)


def _sampled_frames(args: argparse.Namespace) -> tuple[list, tuple[int, int], int]:
    """Frames spread over the video, or over `--duration` seconds of a live source, and how many
    frames were read."""
    if source_kind(args.input) is SourceKind.FILE:
        return _file_frames(Path(args.input), args.quiet)
    return _live_frames(args.input, source_options(args), args.duration, args.quiet)


def _live_frames(spec: str, options: SourceOptions, duration_s: float,
                 quiet: bool) -> tuple[list, tuple[int, int], int]:
    """One frame each time another `SAMPLE_FRAMES`th of `duration_s` has passed."""
    interval_s, seen, label = duration_s / SAMPLE_FRAMES, 0, input_label(spec)
    kept: list[np.ndarray] = []
    with LiveSource(spec, options) as source, tqdm(total=SAMPLE_FRAMES, unit="frame", desc=f"sampling {label}",
                                                   disable=quiet or None, file=sys.stderr) as progress:
        started_s = None
        for frame in source:
            seen += 1
            started_s = frame.arrival_s if started_s is None else started_s
            if frame.arrival_s - started_s >= len(kept) * interval_s:
                kept.append(frame.image)
                progress.update()
                if len(kept) == SAMPLE_FRAMES:
                    break
    if len(kept) < SAMPLE_FRAMES:
        why = source.lost or "the source ended"
        if len(kept) < MIN_LIVE_SAMPLES:
            raise UserError(f"{label}: {why} after {len(kept)} of the {SAMPLE_FRAMES} frames to sample")
        print(f"lanetrack setup: warning: {label}: {why}: set up from the {counted(len(kept), 'frame')} sampled before",
              file=sys.stderr)
    return kept, source.info.size, seen


def _file_frames(path: Path, quiet: bool) -> tuple[list, tuple[int, int], int]:
    """Frames spread over a video file (the decoder's frame count, which may be an estimate)."""
    info, frames = read_frames(path)
    wanted = set(sample_indices(info.frame_count or SAMPLE_FRAMES))
    last = max(wanted) if wanted else 0
    kept, seen = [], 0
    with tqdm(total=last + 1, unit="frame", desc=f"reading {path.name}", disable=quiet or None,
              file=sys.stderr) as progress:
        for index, frame in enumerate(frames):
            seen = index + 1
            if index in wanted:
                kept.append(frame)
            progress.update()
            if index >= last:
                frames.close()
                break
    return kept, info.size, seen


def run(args: argparse.Namespace) -> int:
    preview = args.preview or args.output.with_name(f"{args.output.stem}.preview.png")
    if args.output.suffix.lower() != ".toml":
        raise UserError(f"--output {args.output}: a preset is a .toml file")
    if preview.suffix.lower() != ".png":
        raise UserError(f"--preview {preview}: the preview is a .png file")
    check_distinct({"-o": args.output, "--preview": preview},
                   {"the input": input_file(args.input), "the calibration (--calibration)": args.calibration})
    camera = None if args.calibration is None else CameraModel.load(args.calibration)
    outputs = [OutputFile(args.output, overwrite=args.overwrite), OutputFile(preview, overwrite=args.overwrite)]
    try:
        result, image, seen, seconds = _set_up(args, camera, outputs[0])
        ok, png = cv2.imencode(".png", image)
        if not ok:
            raise UserError(f"{preview}: could not encode the preview")
        outputs[1].tmp.write_bytes(png.tobytes())
    except BaseException as exc:
        for output in outputs:
            output.finish(type(exc), 0)
        if isinstance(exc, OSError):
            raise write_error(preview, exc) from None
        raise
    for output in outputs:
        output.finish(None, 1)
    w, h = result.size
    print(f"{input_label(args.input)}: {w}x{h}, {counted(result.frames, 'frame')} sampled of {seen}, {seconds:.1f} s")
    for line in describe(result):
        print(f"  {line}")
    print(f"wrote {args.output}, {preview}")
    print(f"next: lanetrack process {args.input} --config {args.output}")
    return 0


def _set_up(args: argparse.Namespace, lens: CameraModel | None,
            preset: OutputFile) -> tuple[SetupResult, np.ndarray, int, float]:
    """Measure, write the preset to its temporary file and read it back as `process` will."""
    started = time.perf_counter()
    frames, size, seen = _sampled_frames(args)
    camera = CameraModel.ideal(size) if lens is None else lens.scaled_to(size)
    try:
        point = None
        if args.vanishing_point is not None:  # the frames setup measures are undistorted
            x, y = camera.undistort_points(np.array([args.vanishing_point]))[0]
            point = (float(x), float(y))
        result = measure_setup(frames, camera, lane_width_m=args.lane_width, dash_period_m=args.dash_period,
                               vanishing_point=point)
    except RoadGeometryError as exc:
        raise UserError(f"{args.input}: cannot set up this camera: {exc}") from None
    calibration = None
    if args.calibration is not None:
        calibration = Path(os.path.relpath(args.calibration.resolve(), args.output.resolve().parent)).as_posix()
    text = preset_toml(result, args.output.stem, calibration, args.lane_width)
    preset.tmp.write_text(text, encoding="utf-8")
    config = load_config(preset.tmp)  # beside the final name: the calibration path resolves the same
    birdseye = build_birdseye(camera, config.perspective)
    image = preview_image(result, birdseye.warp(frames[result.preview_index]))
    return result, image, seen, time.perf_counter() - started

"""`lanetrack setup`: a preset for a new camera from its own video (see lanetrack.camera_setup)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from lanetrack.birdseye import build_birdseye
from lanetrack.camera import CameraModel
from lanetrack.camera_setup import (
    DEFAULT_DASH_PERIOD_M,
    SAMPLE_FRAMES,
    SetupResult,
    describe,
    measure_setup,
    preset_toml,
    preview_image,
    sample_indices,
)
from lanetrack.config import load_config
from lanetrack.outputs import OutputFile, check_distinct, write_error
from lanetrack.road_geometry import RoadGeometryError
from lanetrack.video import read_frames

from ..errors import UserError


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number of meters, got {text!r}")
    return value


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "setup", help="write a preset for a new camera from its own video (quad, scales, preview)")
    parser.add_argument("input", type=Path, help="a video of the camera driving on a marked road")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="PRESET.toml", help="preset to write")
    parser.add_argument("--calibration", type=Path, default=None, metavar="CAMERA.json",
                        help="the camera's calibration (from `lanetrack calibrate`): undistorts the frames"
                             " and derives ym_per_px; without it ym_per_px is estimated")
    parser.add_argument("--lane-width", type=_positive, default=3.7, metavar="M",
                        help="width of the lane in the video, meters (default 3.7)")
    parser.add_argument("--dash-period", type=_positive, default=DEFAULT_DASH_PERIOD_M, metavar="M",
                        help=f"dash + gap of dashed lane lines, meters (default {DEFAULT_DASH_PERIOD_M:g});"
                             " used for ym_per_px without a calibration")
    parser.add_argument("--preview", type=Path, default=None, metavar="PREVIEW.png",
                        help="write a picture of what was found (default: PRESET.preview.png)")
    parser.add_argument("--overwrite", action="store_true", help="replace existing output files")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)


def _sampled_frames(path: Path, quiet: bool) -> tuple[list, tuple[int, int], int]:
    """Frames spread over the video (the decoder's frame count, which may be an estimate)."""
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
    check_distinct({"-o": args.output, "--preview": preview}, {"VIDEO": args.input, "--calibration": args.calibration})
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
    print(f"{args.input.name}: {w}x{h}, {result.frames} frames sampled of {seen}, {seconds:.1f} s")
    for line in describe(result):
        print(f"  {line}")
    print(f"wrote {args.output}, {preview}")
    print(f"next: lanetrack process {args.input} --config {args.output}")
    return 0


def _set_up(args: argparse.Namespace, lens: CameraModel | None,
            preset: OutputFile) -> tuple[SetupResult, np.ndarray, int, float]:
    """Measure, write the preset to its temporary file and read it back as `process` will."""
    started = time.perf_counter()
    frames, size, seen = _sampled_frames(args.input, args.quiet)
    camera = CameraModel.ideal(size) if lens is None else lens.scaled_to(size)
    try:
        result = measure_setup(frames, camera, lane_width_m=args.lane_width, dash_period_m=args.dash_period)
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

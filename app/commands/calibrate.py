"""`lanetrack calibrate`: chessboard photos -> camera calibration JSON."""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from lanetrack.geometry.calibration_checks import plausibility_warnings
from lanetrack.io.files import check_target, write_text_output
from lanetrack.setup.calibration import calibrate, calibration_images

from ..errors import UserError


def board_size(text: str) -> tuple[int, int]:
    match = re.fullmatch(r"(\d+)[xX](\d+)", text)
    if not match or min(int(match[1]), int(match[2])) < 2:
        raise argparse.ArgumentTypeError(f"expected inner corners as COLSxROWS, e.g. 9x6, got {text!r}")
    return int(match[1]), int(match[2])


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("calibrate", help="calibrate a camera from chessboard photos")
    parser.add_argument("images", help="folder of images or a quoted glob pattern, e.g. 'cal/*.jpg'")
    parser.add_argument("--board", type=board_size, default=(9, 6), help="inner corners COLSxROWS (default 9x6)")
    parser.add_argument("-o", "--output", type=Path, default=Path("camera.json"), help="calibration JSON to write")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    files = calibration_images(args.images)
    if not files:
        raise UserError(f"no images found at {args.images}")
    check_target(args.output, args.overwrite)
    result = calibrate(files, args.board)
    write_text_output(args.output, result.to_json() + "\n", overwrite=args.overwrite)
    cam = result.camera
    print(f"used {len(result.used)} of {len(files)} images, RMS reprojection error {cam.rms_px:.3f} px")
    for name, reason in result.rejected.items():
        print(f"  rejected {name}: {reason}")
    print(f"fx={cam.matrix[0, 0]:.1f} fy={cam.matrix[1, 1]:.1f} cx={cam.matrix[0, 2]:.1f} cy={cam.matrix[1, 2]:.1f}"
          f"  dist (k1 k2 p1 p2 k3) = {' '.join(f'{d:.4f}' for d in cam.dist)}")
    for warning in plausibility_warnings(cam.matrix, cam.size, cam.rms_px):
        print(f"lanetrack calibrate: warning: {warning}", file=sys.stderr)
    print(f"wrote {args.output}")
    return 0

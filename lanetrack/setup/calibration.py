"""Chessboard calibration: finds a board's inner corners in photos of it and fits the lens
model (`lanetrack.geometry.camera.CameraModel`) to them.

Corners are sub-pixel, board coordinates are in squares (the lens model does not need the
square's size); images of a size other than the most common one are cropped when barely larger,
and rejected otherwise, each with its reason.
"""

from __future__ import annotations

import glob
import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from lanetrack.geometry.calibration_checks import reprojection_rms_px
from lanetrack.geometry.camera import CalibrationError, CameraModel

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
SUBPIX_WINDOW = (11, 11)
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
MIN_CALIBRATION_IMAGES = 3
MAX_SIZE_SLACK_PX = 4  # images this much larger than the common size are cropped, not rejected


@dataclass
class CalibrationResult:
    """What `calibrate` found: the model plus which images were used and why others were not."""

    camera: CameraModel
    board: tuple[int, int]
    used: list[str] = field(default_factory=list)
    rejected: dict[str, str] = field(default_factory=dict)
    per_image_rms_px: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(
            {
                **self.camera.to_dict(),
                "board_inner_corners": list(self.board),
                "used": self.used,
                "rejected": self.rejected,
                "per_image_rms_px": {k: round(v, 4) for k, v in self.per_image_rms_px.items()},
            },
            indent=2,
        )


def calibration_images(pattern_or_dir: str) -> list[Path]:
    """Image files of a folder, or matching a glob pattern, sorted by name."""
    path = Path(pattern_or_dir)
    if path.is_dir():
        files = [p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
    else:
        files = [Path(p) for p in glob.glob(pattern_or_dir)]
    return sorted(files, key=lambda p: p.name)


def find_board_corners(gray: np.ndarray, board: tuple[int, int]) -> np.ndarray | None:
    """Sub-pixel chessboard inner corners (N, 1, 2) float32, or None when the board is not found."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, board, flags=flags)
    if not found:
        return None
    return cv2.cornerSubPix(gray, corners, SUBPIX_WINDOW, (-1, -1), SUBPIX_CRITERIA)


def calibrate(files: list[Path], board: tuple[int, int]) -> CalibrationResult:
    """Calibrate from chessboard photos; images of another size are cropped if barely larger."""
    if not files:
        raise CalibrationError("no calibration images found")
    grays: dict[str, np.ndarray] = {}
    rejected: dict[str, str] = {}
    for file in files:
        gray = cv2.imread(str(file), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            rejected[file.name] = "unreadable"
        else:
            grays[file.name] = gray
    if not grays:
        raise CalibrationError("none of the calibration images could be read")
    shapes = [g.shape for g in grays.values()]
    common = max(set(shapes), key=shapes.count)
    template = np.zeros((board[0] * board[1], 3), np.float32)
    template[:, :2] = np.mgrid[0 : board[0], 0 : board[1]].T.reshape(-1, 2)
    names, object_points, image_points = [], [], []
    for name, gray in grays.items():
        extra_h, extra_w = gray.shape[0] - common[0], gray.shape[1] - common[1]
        if not (0 <= extra_h <= MAX_SIZE_SLACK_PX and 0 <= extra_w <= MAX_SIZE_SLACK_PX):
            rejected[name] = f"size {gray.shape[1]}x{gray.shape[0]} differs from {common[1]}x{common[0]}"
            continue
        corners = find_board_corners(gray[: common[0], : common[1]], board)
        if corners is None:
            rejected[name] = f"{board[0]}x{board[1]} corners not found"
            continue
        names.append(name)
        object_points.append(template)
        image_points.append(corners)
    if len(names) < MIN_CALIBRATION_IMAGES:
        raise CalibrationError(
            f"only {len(names)} usable image(s) with {board[0]}x{board[1]} inner corners;"
            f" need at least {MIN_CALIBRATION_IMAGES}"
        )
    size = (common[1], common[0])
    rms, matrix, dist, rvecs, tvecs = cv2.calibrateCamera(object_points, image_points, size, None, None)
    per_image = {}
    for name, obj, img, rvec, tvec in zip(names, object_points, image_points, rvecs, tvecs):
        projected, _ = cv2.projectPoints(obj, rvec, tvec, matrix, dist)
        per_image[name] = reprojection_rms_px(img, projected)
    camera = CameraModel(matrix, dist.reshape(-1)[:5], size, float(rms))
    return CalibrationResult(camera, board, names, rejected, per_image)

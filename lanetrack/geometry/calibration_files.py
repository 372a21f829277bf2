"""Read a camera's intrinsics, distortion and image size from the calibration files of the ecosystem.

The formats, tried in this order:
- lanetrack's own JSON (`lanetrack calibrate`): `camera_matrix` as nested lists, `dist_coeffs`,
  `image_size` [w, h], `rms_px`;
- OpenCV FileStorage YAML or JSON (what OpenCV's calibration sample writes): `camera_matrix` and
  `distortion_coefficients` as `!!opencv-matrix`, `image_width` / `image_height`;
- ROS `camera_info` YAML: the same keys with the matrices as {rows, cols, data};
- plain text with a `K:` line (the 3x3 matrix, 9 numbers row-major) and a `D:` line (the
  distortion), as KITTI's and many datasets' parameter files give them; `#` starts a comment.

Distortion is OpenCV's k1 k2 p1 p2 k3 (fewer coefficients are zero-padded); a model with more
non-zero terms, or a ROS model other than plumb_bob, is refused rather than silently truncated.
A format without an image size gives `size = None`: the intrinsics are then taken at the video's
size (see CameraModel.load).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from lanetrack.errors import LanetrackError

FORMATS = ("lanetrack JSON", "OpenCV FileStorage YAML/JSON (camera_matrix, distortion_coefficients)",
           "ROS camera_info YAML", "plain text with K: and D: lines")
LENS_TERMS = 5  # k1 k2 p1 p2 k3
ROS_MODELS = ("plumb_bob", "rational_polynomial")  # both OpenCV's model; rational is read if k4.. are 0
NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
TEXT_LINE = re.compile(rf"^\s*([A-Za-z_][\w]*)\s*[:=]\s*\[?\s*((?:{NUMBER}[\s,;]*)+)\]?\s*$")


class CalibrationFileError(LanetrackError, ValueError):
    """A calibration file that cannot be read; the message names the file and the formats read."""


class LensFile(NamedTuple):
    """What a calibration file says: K (3x3), k1 k2 p1 p2 k3, (w, h) or None, the fit's RMS or None."""

    matrix: np.ndarray
    dist: np.ndarray
    size: tuple[int, int] | None
    rms_px: float | None


def read_calibration_file(path: Path | str) -> LensFile:
    """The lens of a calibration file in any of the FORMATS; CalibrationFileError when none fits."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise CalibrationFileError(f"{path}: cannot read the calibration file ({exc.strerror})") from None
    reasons = []
    for reader in (_lanetrack_json, _file_storage, _plain_text):
        try:
            found = reader(path, text)
        except (ValueError, KeyError, TypeError, IndexError, cv2.error) as exc:
            reasons.append(str(exc))
            continue
        if found is not None:
            return _checked(path, found)
    detail = f" ({reasons[0]})" if reasons else ""
    raise CalibrationFileError(f"{path}: not a calibration file lanetrack reads{detail}; it reads "
                               + "; ".join(FORMATS))


def _checked(path: Path, lens: LensFile) -> LensFile:
    """The lens with its distortion cut to LENS_TERMS, or an error when that would change it."""
    matrix = np.asarray(lens.matrix, np.float64)
    if matrix.size != 9:
        raise CalibrationFileError(f"{path}: the camera matrix has {matrix.size} numbers, 9 (3x3) expected")
    matrix = matrix.reshape(3, 3)
    dist = np.asarray(lens.dist, np.float64).reshape(-1)
    if np.any(dist[LENS_TERMS:] != 0):
        raise CalibrationFileError(f"{path}: {len(dist)} distortion coefficients; lanetrack's lens model has"
                                   " k1 k2 p1 p2 k3 only (recalibrate with OpenCV's default model)")
    dist = np.concatenate([dist[:LENS_TERMS], np.zeros(max(0, LENS_TERMS - len(dist)))])
    if not (np.all(np.isfinite(matrix)) and np.all(np.isfinite(dist)) and matrix[0, 0] > 0 and matrix[1, 1] > 0
            and matrix[2, 2] == 1):
        raise CalibrationFileError(f"{path}: the camera matrix {matrix.round(3).tolist()} is not a camera's"
                                   " (fx, fy > 0 and a last row 0 0 1 expected)")
    if lens.size is not None and min(lens.size) <= 0:
        raise CalibrationFileError(f"{path}: image size {lens.size[0]}x{lens.size[1]} is not a size")
    return LensFile(matrix, dist, lens.size, lens.rms_px)


def _lanetrack_json(path: Path, text: str) -> LensFile | None:
    try:
        data = json.loads(text)
    except ValueError:
        return None
    if not isinstance(data, dict) or "dist_coeffs" not in data:
        return None  # maybe FileStorage JSON
    size = data.get("image_size")
    return LensFile(np.asarray(data["camera_matrix"], np.float64), np.asarray(data["dist_coeffs"], np.float64),
                    None if size is None else (int(size[0]), int(size[1])), data.get("rms_px"))


def _file_storage(path: Path, text: str) -> LensFile | None:
    """OpenCV FileStorage YAML/JSON and ROS camera_info YAML (cv2.FileStorage parses both)."""
    if "camera_matrix" not in text:
        return None
    flags = cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY
    flags |= cv2.FILE_STORAGE_FORMAT_JSON if text.lstrip().startswith("{") else cv2.FILE_STORAGE_FORMAT_YAML
    try:
        storage = cv2.FileStorage(text, flags)
    except (cv2.error, SystemError) as exc:  # OpenCV raises a parse error as either
        cause = exc.__cause__ if exc.__cause__ is not None else exc
        raise ValueError(f"unparsable: {str(cause).strip().splitlines()[-1]}") from None
    try:
        if storage.getNode("distortion_model").isString():
            model = storage.getNode("distortion_model").string()
            if model not in ROS_MODELS:
                raise ValueError(f"distortion model {model!r}, lanetrack's lens is OpenCV's plumb_bob")
        matrix = _matrix(storage.getNode("camera_matrix"), "camera_matrix")
        dist = _matrix(storage.getNode("distortion_coefficients"), "distortion_coefficients")
        width, height = storage.getNode("image_width"), storage.getNode("image_height")
        size = None if width.empty() or height.empty() else (int(width.real()), int(height.real()))
        rms = storage.getNode("avg_reprojection_error")
        return LensFile(matrix, dist, size, None if rms.empty() else float(rms.real()))
    finally:
        storage.release()


def _matrix(node: cv2.FileNode, key: str) -> np.ndarray:
    """A FileStorage matrix node: `!!opencv-matrix` or a {rows, cols, data} map (ROS)."""
    if node.empty():
        raise ValueError(f"no {key}")
    if node.isMap() and not node.getNode("dt").empty():  # only an opencv-matrix has its element type
        return np.asarray(node.mat(), np.float64)
    data = node.getNode("data") if node.isMap() else node
    if not data.isSeq():
        raise ValueError(f"{key} has no data list")
    return np.array([data.at(i).real() for i in range(data.size())], np.float64)


def _plain_text(path: Path, text: str) -> LensFile | None:
    values: dict[str, np.ndarray] = {}
    for line in text.splitlines():
        match = TEXT_LINE.match(line.split("#", 1)[0])
        if match:
            values[match[1]] = np.array(re.findall(NUMBER, match[2]), np.float64)
    if "K" not in values:
        return None
    if len(values["K"]) != 9:
        raise ValueError(f"K: has {len(values['K'])} numbers, 9 expected")
    size = values.get("S", values.get("size"))  # KITTI's calib_cam_to_cam names the size S
    return LensFile(values["K"], values.get("D", np.zeros(LENS_TERMS)),
                    None if size is None or len(size) != 2 else (int(size[0]), int(size[1])), None)

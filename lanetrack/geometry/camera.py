"""Camera model: the lens, (un)distortion of points and undistortion maps.

The lens is OpenCV's pinhole + (k1, k2, p1, p2, k3) model. A model calibrated at one size is
scaled to another frame size (the intrinsics scale with the frame, distortion coefficients are
unitless), so a 1280x720 calibration serves a 640x360 copy of the same video. A calibration
file without an image size (see calibration_files) gives a model whose `size` is only nominal
(`size_known` False): its intrinsics are taken at the video's size, unscaled.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from lanetrack.errors import LanetrackError
from lanetrack.geometry.calibration_files import read_calibration_file

if TYPE_CHECKING:
    from lanetrack.config import LanetrackConfig

UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)  # to ~1e-6 px
ZERO_VECTOR = np.zeros(3)  # no rotation, no translation: projectPoints applies only the lens
ZERO_VECTOR.flags.writeable = False


class CalibrationError(LanetrackError, ValueError):
    """Calibration cannot be done or loaded."""


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics `matrix` (3x3), distortion `dist` (k1 k2 p1 p2 k3) for frames of `size` (w, h)."""

    matrix: np.ndarray
    dist: np.ndarray
    size: tuple[int, int]
    rms_px: float | None = None
    size_known: bool = True  # False: the file gave no size, `size` is nominal (see the module docstring)

    @classmethod
    def ideal(cls, size: tuple[int, int]) -> CameraModel:
        """A distortion-free camera, for footage without a calibration (frames used as they are)."""
        w, h = size
        focal = float(max(w, h))
        matrix = np.array([[focal, 0, w / 2], [0, focal, h / 2], [0, 0, 1]], dtype=np.float64)
        return cls(matrix, np.zeros(5), (w, h))

    @property
    def is_ideal(self) -> bool:
        return not np.any(self.dist)

    @cached_property
    def inverse_matrix(self) -> np.ndarray:
        """K⁻¹ (pixels -> ray directions), computed once: boundaries go through `distort_points`
        every frame."""
        return np.linalg.inv(self.matrix)

    @classmethod
    def load(cls, path: Path | str) -> CameraModel:
        """The camera of a calibration file in any format calibration_files reads."""
        lens = read_calibration_file(path)
        nominal = (round(2 * lens.matrix[0, 2]), round(2 * lens.matrix[1, 2]))
        return cls(lens.matrix, lens.dist, lens.size or nominal, lens.rms_px, lens.size is not None)

    def scaled_to(self, size: tuple[int, int]) -> CameraModel:
        """The same lens for frames of another size; aspect ratio must match within 1%."""
        if not self.size_known:
            return CameraModel(self.matrix, self.dist, (int(size[0]), int(size[1])), self.rms_px)
        if tuple(size) == tuple(self.size):
            return self
        sx, sy = size[0] / self.size[0], size[1] / self.size[1]
        if abs(sx / sy - 1) > 0.01:
            raise CalibrationError(
                f"video is {size[0]}x{size[1]} but the calibration is {self.size[0]}x{self.size[1]}"
                " with another aspect ratio; calibrate this camera at this size"
            )
        matrix = self.matrix.copy()
        matrix[0] *= sx
        matrix[1] *= sy
        return CameraModel(matrix, self.dist.copy(), (int(size[0]), int(size[1])), self.rms_px)

    def to_dict(self) -> dict[str, object]:
        """The lens in the calibration file's format (`load` reads it back)."""
        return {
            "camera_matrix": self.matrix.round(6).tolist(),
            "dist_coeffs": self.dist.round(8).tolist(),
            "dist_model": "k1 k2 p1 p2 k3",
            "image_size": list(self.size),
            "rms_px": round(float(self.rms_px or 0.0), 4),
        }

    def undistort_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """Fixed-point remap maps (CV_16SC2) from the undistorted image to the input, built once."""
        return cv2.initUndistortRectifyMap(self.matrix, self.dist, None, self.matrix, self.size, cv2.CV_16SC2)

    def distort_points(self, points: np.ndarray) -> np.ndarray:
        """Undistorted pixel coordinates (N, 2) -> where they appear in the input image."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if self.is_ideal or len(points) == 0:
            return points.copy()
        normalized = np.column_stack([points, np.ones(len(points))]) @ self.inverse_matrix.T
        projected, _ = cv2.projectPoints(normalized, ZERO_VECTOR, ZERO_VECTOR, self.matrix, self.dist)
        return projected.reshape(-1, 2)

    def undistort_points(self, points: np.ndarray, *, normalized: bool = False) -> np.ndarray:
        """Input-image pixel coordinates (N, 2) -> undistorted pixel coordinates (or, `normalized`,
        the ray directions x/z, y/z). Iterated to 1e-10 (OpenCV stops after 5 iterations by
        default, ~0.3 px off in the corners at k1=-0.25), so it inverts `distort_points`."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
        if len(points) == 0 or (self.is_ideal and not normalized):
            return points.reshape(-1, 2).copy()
        target = None if normalized else self.matrix
        return cv2.undistortPoints(points, self.matrix, self.dist, None, target,
                                   criteria=UNDISTORT_CRITERIA).reshape(-1, 2)



def camera_for(config: LanetrackConfig, size: tuple[int, int]) -> CameraModel:
    """The configured camera at this video's size (ideal when uncalibrated)."""
    camera_config = config.camera
    if camera_config.calibration is None:
        return CameraModel.ideal(size)
    camera = CameraModel.load(camera_config.calibration)
    if camera.size_known and tuple(camera.size) != tuple(size) and camera_config.on_size_mismatch == "error":
        raise CalibrationError(
            f"video is {size[0]}x{size[1]} but the camera was calibrated at {camera.size[0]}x{camera.size[1]}"
            " (set camera.on_size_mismatch = \"scale\" to scale the intrinsics)"
        )
    return camera.scaled_to(size)

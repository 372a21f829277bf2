"""Checks on a chessboard calibration: each image's reprojection error, and whether the lens is plausible.

Points are pixel coordinates in any of OpenCV's shapes ((N, 2) or (N, 1, 2)); both sides are
flattened to (N, 2) before they are compared, so one image's error is never a broadcast N x N.
The plausibility limits are wide: a result outside them is almost surely a bad calibration (too
few or too similar board poses, a wrong board size), not an unusual lens.
"""

from __future__ import annotations

import numpy as np

MAX_PLAUSIBLE_RMS_PX = 2.0  # a good chessboard calibration reprojects within about 1 px
MAX_CENTRE_OFFSET = 0.2  # principal point from the image centre, as a share of the image's width / height
FOCAL_WIDTHS = (0.3, 3.0)  # focal length in image widths: ~160 deg to ~19 deg of horizontal view


def reprojection_rms_px(detected: np.ndarray, projected: np.ndarray) -> float:
    """RMS distance (px) between one image's detected corners and the model's projection of them."""
    detected_px = np.asarray(detected, np.float64).reshape(-1, 2)
    projected_px = np.asarray(projected, np.float64).reshape(-1, 2)
    if detected_px.shape != projected_px.shape:
        raise ValueError(f"{len(detected_px)} detected corners against {len(projected_px)} projected")
    return float(np.sqrt(np.mean(np.sum((projected_px - detected_px) ** 2, axis=1))))


def plausibility_warnings(matrix: np.ndarray, size: tuple[int, int], rms_px: float | None) -> list[str]:
    """Why a calibration of frames of `size` (w, h) looks wrong, one sentence each (none: plausible)."""
    w, h = size
    fx, fy, cx, cy = matrix[0, 0], matrix[1, 1], matrix[0, 2], matrix[1, 2]
    out = []
    if rms_px is not None and rms_px > MAX_PLAUSIBLE_RMS_PX:
        out.append(f"RMS reprojection error {rms_px:.2f} px is above {MAX_PLAUSIBLE_RMS_PX:g} px: check the board"
                   " size and drop blurred or badly detected images")
    if abs(cx - w / 2) > MAX_CENTRE_OFFSET * w or abs(cy - h / 2) > MAX_CENTRE_OFFSET * h:
        out.append(f"principal point ({cx:.0f}, {cy:.0f}) is far from the image centre ({w / 2:.0f}, {h / 2:.0f}):"
                   " photograph the board in more positions, corners of the image included")
    low, high = FOCAL_WIDTHS
    for name, focal in (("fx", fx), ("fy", fy)):
        if not low * w <= focal <= high * w:
            out.append(f"focal length {name} = {focal:.0f} px is outside {low:g}-{high:g} x the image width"
                       f" ({low * w:.0f}-{high * w:.0f} px): photograph the board at more angles and distances")
    return out

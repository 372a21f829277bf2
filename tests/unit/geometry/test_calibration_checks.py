"""calibrate's per-image reprojection error on boards it can check, and the warnings for implausible lenses."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from lanetrack_cli.cli import main

from lanetrack.geometry.calibration_checks import plausibility_warnings, reprojection_rms_px
from lanetrack.setup.calibration import calibrate

BOARD = (9, 6)
SQUARE_PX = 40
SIZE = (640, 480)


def board_photo(homography: np.ndarray) -> np.ndarray:
    """A flat chessboard of BOARD inner corners (one square a unit, a square's border round it) seen
    through `homography` from its plane's units to pixels."""
    cols, rows = BOARD[0] + 1, BOARD[1] + 1
    squares = (np.indices((rows, cols)).sum(axis=0) % 2 * 255).astype(np.uint8)
    flat = cv2.resize(squares, (cols * SQUARE_PX, rows * SQUARE_PX), interpolation=cv2.INTER_NEAREST)
    flat = cv2.copyMakeBorder(flat, SQUARE_PX, SQUARE_PX, SQUARE_PX, SQUARE_PX, cv2.BORDER_CONSTANT, value=255)
    plane_from_flat = np.diag([1 / SQUARE_PX, 1 / SQUARE_PX, 1.0])
    photo = cv2.warpPerspective(flat, homography @ plane_from_flat, SIZE, flags=cv2.INTER_AREA, borderValue=200)
    return cv2.GaussianBlur(photo, (3, 3), 0)


def board_files(tmp_path, principal_point=(320.0, 240.0), count: int = 10):
    """Photos of the board in `count` poses through a pinhole camera of focal length 600 px."""
    matrix = np.array([[600.0, 0, principal_point[0]], [0, 600.0, principal_point[1]], [0, 0, 1]])
    centre = np.array([(BOARD[0] + 3) / 2, (BOARD[1] + 3) / 2, 0.0])  # of the board, in squares
    rng = np.random.default_rng(5)
    files = []
    for index in range(count):
        rotation, _ = cv2.Rodrigues(rng.uniform(-0.45, 0.45, 3))
        offset = np.array([rng.uniform(-1.5, 1.5), rng.uniform(-1.0, 1.0), rng.uniform(19, 23)])
        offset[:2] += (np.array([320.0, 240.0]) - principal_point) * offset[2] / 600  # keep it in view
        translation = offset - rotation @ centre
        homography = matrix @ np.column_stack([rotation[:, 0], rotation[:, 1], translation])
        files.append(tmp_path / f"board{index}.png")
        cv2.imwrite(str(files[-1]), board_photo(homography))
    return files


def test_per_image_rms_is_of_each_corner_with_its_own_projection(tmp_path):
    result = calibrate(board_files(tmp_path), BOARD)
    assert len(result.used) >= 6
    assert result.camera.rms_px < 0.5
    # (N, 2) against (N, 1, 2) used to broadcast to N x N: hundreds of px on a sub-pixel fit
    assert max(result.per_image_rms_px.values()) < 1.0


def test_reprojection_rms_takes_either_shape():
    detected = np.arange(12, dtype=np.float32).reshape(6, 2)
    projected = (detected + [3.0, 4.0]).reshape(6, 1, 2)
    assert reprojection_rms_px(detected, projected) == pytest.approx(5.0)
    with pytest.raises(ValueError, match="6 detected corners against 5"):
        reprojection_rms_px(detected, projected[:5])


def test_a_plausible_lens_has_no_warning():
    matrix = np.array([[1156.0, 0, 671], [0, 1151, 389], [0, 0, 1]])
    assert plausibility_warnings(matrix, (1280, 720), 1.0) == []


@pytest.mark.parametrize(("matrix", "rms", "words"), [
    ([[1156, 0, 640], [0, 1151, 360], [0, 0, 1]], 4.4, "RMS reprojection error 4.40 px"),
    ([[1156, 0, 76], [0, 1151, 360], [0, 0, 1]], 1.0, "principal point (76, 360)"),
    ([[200, 0, 640], [0, 200, 360], [0, 0, 1]], 1.0, "fx = 200 px is outside 0.3-3 x"),
    ([[9000, 0, 640], [0, 9000, 360], [0, 0, 1]], 1.0, "fy = 9000 px"),
])
def test_an_implausible_lens_warns(matrix, rms, words):
    warnings = plausibility_warnings(np.array(matrix, np.float64), (1280, 720), rms)
    assert any(words in w for w in warnings), warnings


def test_calibrate_warns_on_an_implausible_result_only(tmp_path, capsys):
    good, bad = tmp_path / "good", tmp_path / "bad"
    good.mkdir()
    bad.mkdir()
    board_files(good)
    board_files(bad, principal_point=(110.0, 240.0))
    assert main(["calibrate", str(good), "-o", str(tmp_path / "good.json")]) == 0
    assert "warning" not in capsys.readouterr().err
    assert main(["calibrate", str(bad), "-o", str(tmp_path / "bad.json")]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(warnings) == 1 and warnings[0].startswith("lanetrack calibrate: warning: principal point (11")

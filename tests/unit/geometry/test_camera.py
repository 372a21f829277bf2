"""Calibration on the real chessboard photos and on boards rendered through a known lens."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lanetrack.geometry.camera import CalibrationError, CameraModel
from lanetrack.setup.calibration import calibrate, calibration_images, find_board_corners
from tests.support.paths import UDACITY, require

BOARD = (9, 6)


def row_straightness(corners: np.ndarray, board: tuple[int, int]) -> float:
    """RMS distance of corners from a straight line fitted to each board row."""
    points = corners.reshape(board[1], board[0], 2)
    residuals = []
    for row in points:
        vx, vy, x0, y0 = cv2.fitLine(row.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
        residuals.append(np.abs((row[:, 0] - x0) * vy - (row[:, 1] - y0) * vx))
    return float(np.sqrt(np.mean(np.square(residuals))))


@pytest.fixture(scope="module")
def udacity_calibration():
    return calibrate(calibration_images(str(require(UDACITY / "camera_cal"))), BOARD)


def test_udacity_calibration_meets_targets(udacity_calibration):
    assert len(udacity_calibration.used) >= 17
    assert udacity_calibration.camera.rms_px < 1.5
    assert set(udacity_calibration.rejected) | set(udacity_calibration.used) == {
        p.name for p in (UDACITY / "camera_cal").glob("*.jpg")
    }


def test_undistortion_straightens_board_rows(udacity_calibration):
    # calibration3 has the board nearest the image corner, where the barrel distortion is strongest
    camera = udacity_calibration.camera
    image = cv2.imread(str(UDACITY / "camera_cal" / "calibration3.jpg"), cv2.IMREAD_GRAYSCALE)
    before = find_board_corners(image, BOARD)
    map1, map2 = camera.undistort_maps()
    after = find_board_corners(cv2.remap(image, map1, map2, cv2.INTER_LINEAR), BOARD)
    assert before is not None and after is not None
    assert row_straightness(before, BOARD) >= 3 * row_straightness(after, BOARD)


def render_board(camera: CameraModel, rvec, tvec, square_px: int = 40) -> np.ndarray:
    """A chessboard photographed by `camera` (with its lens distortion) at pose rvec, tvec."""
    cols, rows = BOARD[0] + 1, BOARD[1] + 1
    board = np.kron((np.indices((rows, cols)).sum(0) % 2) * 255, np.ones((square_px, square_px))).astype(np.uint8)
    board = cv2.copyMakeBorder(board, square_px, square_px, square_px, square_px, cv2.BORDER_CONSTANT, value=255)
    # board pixel (u, v) <-> board plane point ((u - square) / square - 1, ...) in squares
    corners_px = np.float32([[0, 0], [board.shape[1], 0], [board.shape[1], board.shape[0]], [0, board.shape[0]]])
    plane = np.c_[(corners_px - 2 * square_px) / square_px + 0.0, np.zeros(4)].astype(np.float64)
    ideal = CameraModel(camera.matrix, np.zeros(5), camera.size)
    projected, _ = cv2.projectPoints(plane, rvec, tvec, ideal.matrix, ideal.dist)
    homography = cv2.getPerspectiveTransform(corners_px, projected.reshape(-1, 2).astype(np.float32))
    w, h = camera.size
    pinhole = cv2.warpPerspective(board, homography, (w, h), borderValue=128)
    grid = np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1).reshape(-1, 2).astype(np.float64)
    source = camera.undistort_points(grid).reshape(h, w, 2).astype(np.float32)
    return cv2.remap(pinhole, source[..., 0], source[..., 1], cv2.INTER_LINEAR, borderValue=128)


def test_calibration_recovers_a_known_lens(tmp_path):
    truth = CameraModel(np.array([[700.0, 0, 320], [0, 700.0, 240], [0, 0, 1]]),
                        np.array([-0.25, 0.08, 0.0, 0.0, 0.0]), (640, 480))
    rng = np.random.default_rng(3)
    files = []
    for index in range(8):
        rvec = rng.uniform(-0.35, 0.35, 3)
        tvec = np.array([rng.uniform(-5, -3), rng.uniform(-3.5, -2), rng.uniform(14, 18)])
        path = tmp_path / f"board{index}.png"
        cv2.imwrite(str(path), render_board(truth, rvec, tvec))
        files.append(path)
    result = calibrate(files, BOARD)
    assert len(result.used) >= 6
    assert result.camera.rms_px < 0.5
    assert result.camera.matrix[0, 0] == pytest.approx(700, rel=0.03)
    assert result.camera.dist[0] == pytest.approx(-0.25, abs=0.05)


def test_too_few_images_is_a_clear_error(tmp_path):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 128, np.uint8))
    with pytest.raises(CalibrationError, match="need at least 3"):
        calibrate([blank], BOARD)


def test_scaling_keeps_the_lens_and_refuses_other_aspect(udacity_camera):
    half = udacity_camera.scaled_to((640, 360))
    assert half.matrix[0, 0] == pytest.approx(udacity_camera.matrix[0, 0] / 2)
    assert np.array_equal(half.dist, udacity_camera.dist)
    point = np.array([[100.0, 80.0]])
    assert np.allclose(half.distort_points(point) * 2, udacity_camera.distort_points(point * 2), atol=1e-6)
    with pytest.raises(CalibrationError, match="aspect ratio"):
        udacity_camera.scaled_to((640, 480))


def test_distort_and_undistort_are_inverse(udacity_camera):
    points = np.array([[10.0, 700.0], [640.0, 360.0], [1200.0, 100.0]])
    assert np.allclose(udacity_camera.undistort_points(udacity_camera.distort_points(points)), points, atol=0.05)

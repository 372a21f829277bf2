"""The fused bird's-eye remap and the point transforms between image spaces."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lanetrack.config import PerspectiveConfig
from lanetrack.geometry.birdseye import build_birdseye, derive_ym_per_px, homography, road_pose
from lanetrack.geometry.camera import CameraModel


def test_fused_remap_equals_undistort_then_warp(udacity_camera, road_images):
    config = PerspectiveConfig(work_scale=1.0)
    birdseye = build_birdseye(udacity_camera, config)
    map1, map2 = udacity_camera.undistort_maps()
    for frame in road_images[:2]:
        reference = cv2.warpPerspective(cv2.remap(frame, map1, map2, cv2.INTER_LINEAR),
                                        homography(config, udacity_camera.size), config.size)
        difference = np.abs(birdseye.warp(frame).astype(int) - reference.astype(int))
        assert difference.mean() < 1.5
        assert reference.std() > 10  # a road, not a blank image, was compared


def test_point_transforms_round_trip(udacity_birdseye):
    canvas = np.array([[320.0, 700.0], [960.0, 700.0], [640.0, 10.0]])
    back = udacity_birdseye.input_to_canvas(udacity_birdseye.canvas_to_input(canvas))
    assert np.allclose(back, canvas, atol=0.05)


def test_warp_does_not_modify_input(udacity_birdseye):
    frame = np.random.default_rng(0).integers(0, 255, (720, 1280, 3), dtype=np.uint8)
    copy = frame.copy()
    udacity_birdseye.warp(frame)
    assert np.array_equal(frame, copy)


def synthetic_quad(camera: CameraModel, height: float, pitch_deg: float, near: float, far: float,
                   half_width: float) -> np.ndarray:
    """Image corners of a road rectangle seen by a camera at a height, pitched down by pitch_deg."""
    pitch = np.radians(pitch_deg)
    road = np.array([[-half_width, far, 0], [-half_width, near, 0], [half_width, near, 0], [half_width, far, 0]])
    level = np.c_[road[:, 0], height - road[:, 2], road[:, 1]]  # camera axes: x right, y down, z forward
    tilt = np.array([[1, 0, 0], [0, np.cos(pitch), -np.sin(pitch)], [0, np.sin(pitch), np.cos(pitch)]])
    pixels = (level @ tilt.T) @ camera.matrix.T
    return pixels[:, :2] / pixels[:, 2:]


@pytest.mark.parametrize("pitch_deg", [-2.0, 0.0, 4.0])
def test_y_scale_and_pose_are_derived_from_the_camera(pitch_deg):
    camera = CameraModel(np.array([[1150.0, 0, 640], [0, 1150.0, 360], [0, 0, 1]]), np.zeros(5), (1280, 720))
    near, far, half_width, height = 6.0, 36.0, 1.85, 1.4
    src = synthetic_quad(camera, height, pitch_deg, near, far, half_width)
    config = PerspectiveConfig(src=tuple(map(tuple, src)))
    h = homography(config, camera.size)
    ym = derive_ym_per_px(camera, h, config.xm_per_px)
    assert ym == pytest.approx((far - near) / 720, rel=1e-3)
    pose = road_pose(camera, h, config.xm_per_px, ym)
    assert pose.height_m == pytest.approx(height, rel=1e-3)
    assert pose.pitch_deg == pytest.approx(pitch_deg, abs=0.01)
    assert pose.skew_deg == pytest.approx(0, abs=0.01)


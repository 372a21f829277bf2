"""Calibration files of other tools (OpenCV, ROS, K:/D: text) read into the same camera as lanetrack's JSON."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from lanetrack_cli.cli import main

from lanetrack.config import SAMPLE_VIDEO, CameraConfig, LanetrackConfig
from lanetrack.geometry.calibration_files import CalibrationFileError, read_calibration_file
from lanetrack.geometry.camera import CameraModel, camera_for
from tests.support.paths import DATA_DIR, require

K = np.array([[903.76, 0.0, 695.75], [0.0, 901.97, 224.25], [0.0, 0.0, 1.0]])
D = np.array([-0.364, 0.179, 6.0e-4, -3.9e-4, -0.0538])
SIZE = (1392, 512)
KITTI_PARAMS = DATA_DIR / "real" / "kitti_karlsruhe_camera_params.yaml"


def write_file_storage(path, *, with_size: bool) -> None:
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if with_size:
        storage.write("image_width", SIZE[0])
        storage.write("image_height", SIZE[1])
    storage.write("camera_matrix", K)
    storage.write("distortion_coefficients", D.reshape(5, 1))
    storage.release()


def ros_camera_info() -> str:
    def numbers(values) -> str:
        return ", ".join(f"{v:.8g}" for v in np.ravel(values))
    return (f"image_width: {SIZE[0]}\nimage_height: {SIZE[1]}\ncamera_name: front\ncamera_matrix:\n  rows: 3\n"
            f"  cols: 3\n  data: [{numbers(K)}]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n"
            f"  rows: 1\n  cols: 5\n  data: [{numbers(D)}]\nrectification_matrix:\n  rows: 3\n  cols: 3\n"
            f"  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\nprojection_matrix:\n  rows: 3\n  cols: 4\n"
            f"  data: [{numbers(np.hstack([K, np.zeros((3, 1))]))}]\n")


def kd_text() -> str:
    return (f"#Camera Matrix\nK: {' '.join(f'{v:e}' for v in K.ravel())}\n#distortion coefficients\n"
            f"D: {' '.join(f'{v:e}' for v in D)}")


@pytest.mark.parametrize("name", ["storage.yaml", "storage.yml", "storage.json", "storage_sizeless.yaml",
                                  "ros.yaml", "kd.txt", "kd.yaml", "lanetrack.json"])
def test_each_format_reads_the_same_lens(tmp_path, name):
    path = tmp_path / name
    if name.startswith("storage"):
        write_file_storage(path, with_size="sizeless" not in name)
    elif name == "ros.yaml":
        path.write_text(ros_camera_info())
    elif name.startswith("kd"):
        path.write_text(kd_text())
    else:
        path.write_text(json.dumps(CameraModel(K, D, SIZE).to_dict()))
    lens = read_calibration_file(path)
    np.testing.assert_allclose(lens.matrix, K, rtol=1e-6)
    np.testing.assert_allclose(lens.dist, D, rtol=1e-6)
    assert lens.size == (None if "sizeless" in name or name.startswith("kd") else SIZE)


def test_a_file_without_a_size_takes_the_videos_unscaled(tmp_path):
    path = tmp_path / "kd.txt"
    path.write_text(kd_text())
    camera = CameraModel.load(path)
    assert not camera.size_known
    for size in (SIZE, (1242, 375)):  # any size: the file says nothing to scale from
        at_video = camera_for(LanetrackConfig(camera=CameraConfig(calibration=path, on_size_mismatch="error")), size)
        assert at_video.size == size and at_video.size_known
        np.testing.assert_allclose(at_video.matrix, K)


def test_a_file_with_a_size_still_scales(tmp_path):
    path = tmp_path / "ros.yaml"
    path.write_text(ros_camera_info())
    half = CameraModel.load(path).scaled_to((SIZE[0] // 2, SIZE[1] // 2))
    assert half.matrix[0, 0] == pytest.approx(K[0, 0] / 2)


@pytest.mark.parametrize(("text", "reason"), [
    ("just some notes\n", "it reads lanetrack JSON"),
    ("K: 1 2 3\nD: 0 0 0 0 0\n", "9 expected"),
    ('{"camera_matrix": [[1, 0, 0], [0, 1, 0]], "dist_coeffs": [0]}', "9 \\(3x3\\) expected"),
    ("camera_matrix: [oops\n  - ]:\n", "it reads"),
    ("distortion_model: equidistant\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n"
     "distortion_coefficients:\n  rows: 1\n  cols: 4\n  data: [0.1, 0, 0, 0]\n", "equidistant"),
    (f"K: {' '.join(map(str, K.ravel()))}\nD: -0.3 0.1 0 0 0 0.02 0 0\n", "k1 k2 p1 p2 k3 only"),
])
def test_an_unreadable_file_is_one_clear_line(tmp_path, text, reason):
    path = tmp_path / "camera.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationFileError, match=reason) as raised:
        read_calibration_file(path)
    assert str(path) in str(raised.value) and "\n" not in str(raised.value)


def test_setup_prints_an_unreadable_calibration_as_one_line(tmp_path, capsys):
    bad = tmp_path / "camera.yaml"
    bad.write_text("not a calibration\n")
    assert main(["setup", str(SAMPLE_VIDEO), "--calibration", str(bad), "-o", str(tmp_path / "p.toml")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err and "ROS camera_info" in err


def test_the_shared_kitti_parameters():
    lens = read_calibration_file(require(KITTI_PARAMS))
    assert lens.size is None
    assert lens.matrix[0, 0] == pytest.approx(903.7596) and lens.matrix[1, 2] == pytest.approx(224.2509)
    assert lens.dist[0] == pytest.approx(-0.3639558) and len(lens.dist) == 5


@pytest.mark.slow  # samples and undistorts 60 frames of the clip
def test_setup_reads_the_kitti_parameters_beside_its_video(tmp_path, capsys):
    video = require(DATA_DIR / "real" / "kitti_karlsruhe_first15s.mp4")
    preset = tmp_path / "kitti.toml"
    assert main(["setup", str(video), "--calibration", str(require(KITTI_PARAMS)), "-o", str(preset)]) == 0
    assert "calibrated focal length 904 px" in capsys.readouterr().out
    assert "kitti_karlsruhe_camera_params.yaml" in preset.read_text()

"""Fit the tracker's confidence (lanetrack.tracking.line._CONFIDENCE_WEIGHTS) on the synthetic scenes.

The confidence is meant as the probability that the reported lane is right (every boundary of
the truth within the TuSimple tolerance). This renders each case below at 640x360, tracks it,
records `LaneTracker.confidence_features` and whether the frame's lane is right, fits a logistic
regression on the scenes' own seeds and prints the weights and the reliability table on the same
scenes with other seeds (held out), and that table for the weights in use too (a refit is taken
only where it does better there). The cases include scenes the tracker gets wrong (paint almost
gone, deep shadows over faded paint, a camera the preset does not fit), so that wrong lanes are
in the data:

    python -m scripts.fit_confidence          # from the checkout's root; minutes: 32 clips of 100 frames
"""

from __future__ import annotations

import numpy as np

from lanetrack.config import CONFIG_DIR, load_config
from lanetrack.engine.pipeline import Pipeline
from lanetrack.frame import Frame
from lanetrack.io.video import VideoInfo
from lanetrack.synth.renderer import renderer_for
from lanetrack.synth.rig import PRESET_CAMERA
from lanetrack.synth.scenarios import SCENARIOS, scenario
from lanetrack.tools.evaluate import evaluate
from lanetrack.tracking.lane_tracker import _CONFIDENCE_WEIGHTS

CONFIG = load_config(CONFIG_DIR / "udacity.toml")
SIZE = (640, 360)
FRAMES = 100
HELD_OUT_SEED_OFFSET = 100
L2 = 1e-2
# (scene, its overrides, the camera filming it); the rolled wide camera is not the preset's:
# its lane is off by ~0.7 m (tests/unit/tracking/test_confidence.py checks another scene, on the unrolled one)
HARD_CASES = [("worn_paint", {"paint_contrast": 0.12, "paint_wear": 0.8}, PRESET_CAMERA),
              ("shadows_concrete", {"shadows": 0.7, "paint_contrast": 0.3}, PRESET_CAMERA),
              ("gentle_curves", {"camera_yaw_deg": 4.0}, PRESET_CAMERA),
              ("mixed", {"camera_yaw_deg": -3.5}, PRESET_CAMERA),
              ("tight_curves", {"curvature_scale": 2.5}, PRESET_CAMERA),
              ("mixed", {}, "wide_rolled"), ("easy_straight", {}, "wide_rolled")]


def collect(name: str, seed_offset: int, camera: str = PRESET_CAMERA,
            **overrides) -> tuple[np.ndarray, np.ndarray]:
    """Features and rightness of the detected frames of one case."""
    base = scenario(name, size=SIZE, duration_s=FRAMES / 25.0, **overrides)
    scene = scenario(name, size=SIZE, duration_s=FRAMES / 25.0, seed=base.seed + seed_offset, **overrides)
    renderer, pipeline = renderer_for(scene, CONFIG, camera), Pipeline(CONFIG, VideoInfo(*SIZE, scene.fps, FRAMES))
    features, right = [], []
    for index in range(FRAMES):
        rendered = renderer.frame(index)
        result = pipeline.process(Frame(index, index / scene.fps, rendered.image, 0.0))
        if not result.lane.detected:
            continue
        features.append(pipeline.detector.confidence_features(dict(zip(("left", "right"), result.lane.accepted))))
        report = evaluate([rendered.truth], [result.record.to_dict()])
        right.append(report.confidence[0].share_right == 1.0)
    return np.array(features).reshape(-1, len(_CONFIDENCE_WEIGHTS) - 1), np.array(right, float)  # a case may detect nothing


def dataset(seed_offset: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features, rightness and case (its description) of the detected frames of every case."""
    cases = [(name, {}, PRESET_CAMERA) for name in SCENARIOS] + HARD_CASES
    parts = [collect(name, seed_offset, camera, **overrides) for name, overrides, camera in cases]
    labels = [" ".join([name, *(f"{key}={value}" for key, value in overrides.items()),
                        *([] if camera == PRESET_CAMERA else [f"camera={camera}"])])
              for name, overrides, camera in cases]
    return (np.vstack([x for x, _ in parts]), np.concatenate([y for _, y in parts]),
            np.repeat(labels, [len(y) for _, y in parts]))


def fit_logistic(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Weights (bias first) of a logistic regression, by Newton steps with a small L2 penalty."""
    design = np.c_[np.ones(len(x)), x]
    weights = np.zeros(design.shape[1])
    for _ in range(50):
        p = 1 / (1 + np.exp(-design @ weights))
        gradient = design.T @ (p - y) + L2 * weights
        hessian = (design * (p * (1 - p))[:, None]).T @ design + L2 * np.eye(len(weights))
        weights -= np.linalg.solve(hessian, gradient)
    return weights


def reliability(weights: np.ndarray, x: np.ndarray, y: np.ndarray, cases: np.ndarray) -> None:
    """The reliability table (confidence bins vs share right) of `weights` on frames `x`, `y`,
    and per case with wrong frames how many of them are below 0.3."""
    confidence = 1 / (1 + np.exp(-(np.c_[np.ones(len(x)), x] @ weights)))
    print("| confidence | frames | share right |\n|---|---|---|")
    for low in np.arange(0, 1, 0.1):
        inside = (confidence >= low) & (confidence < low + 0.1 + 1e-9 * (low > 0.85))
        if inside.any():
            print(f"| {low:.1f}-{low + 0.1:.1f} | {inside.sum()} | {y[inside].mean():.1%} |")
    high, wrong = confidence >= 0.8, y == 0
    print(f"confidence >= 0.8: right {y[high].mean():.1%} of {high.sum()};"
          f" wrong frames below 0.3: {(wrong & (confidence < 0.3)).sum()} of {wrong.sum()}")
    for case in dict.fromkeys(cases[wrong]):
        inside = wrong & (cases == case)
        print(f"  {case}: {(inside & (confidence < 0.3)).sum()} of {inside.sum()} wrong frames below 0.3")


def main() -> None:
    x, y, _ = dataset(0)
    weights = fit_logistic(x, y)
    print("_CONFIDENCE_WEIGHTS =", np.round(weights, 3).tolist())
    x_test, y_test, cases = dataset(HELD_OUT_SEED_OFFSET)
    print(f"held out: {len(y_test)} frames, {y_test.mean():.1%} right; the weights fitted now:")
    reliability(weights, x_test, y_test, cases)
    print("the weights in use (lanetrack.tracking.line._CONFIDENCE_WEIGHTS):")
    reliability(_CONFIDENCE_WEIGHTS, x_test, y_test, cases)


if __name__ == "__main__":
    main()

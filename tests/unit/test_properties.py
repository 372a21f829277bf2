"""Property tests (hypothesis): random frames, masks, quads, polynomials and config values through
each stage and the tracker raise nothing but the project's own errors and never put NaN or
infinity into the telemetry. Frames are small (the preset scales to them) and example counts
bounded, so the file runs in seconds; a failure prints the smallest example hypothesis found.
"""

from __future__ import annotations

import json
import math

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from lanetrack.config import CONFIG_DIR, DEFAULT_CONFIG, ConfigError, load_config
from lanetrack.engine.pipeline import Pipeline
from lanetrack.geometry.camera import CameraModel
from lanetrack.geometry.measure import measure_lane
from lanetrack.io.video import VideoInfo
from lanetrack.sources.files import frames_in_memory
from lanetrack.stages.search import look_ahead_search, sliding_window_search
from lanetrack.tracking.lane_tracker import LaneTracker
from tests.support.masks import draw_lane_mask

SMALL = VideoInfo(160, 90, 25.0)  # the presets' 16:9, at an eighth of their size
CONFIG = load_config(DEFAULT_CONFIG)
PROPERTY = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def finite_json(record: dict) -> None:
    """The record as the telemetry writes it: JSON without NaN/inf, every number finite."""
    json.dumps(record, allow_nan=False)
    numbers = [v for v in record.values() if isinstance(v, float)]
    numbers += [x for name in ("left_x", "right_x") for x in record[name] if x is not None]
    assert all(math.isfinite(v) for v in numbers), record


@st.composite
def frames(draw, count: int = 3) -> list[np.ndarray]:
    """Frames a camera can give: noise, flat colours (black, white, saturated), stripes, or lanes
    painted on a grey road, mixed in one clip (a flash, a tunnel)."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    shape = (SMALL.height, SMALL.width, 3)
    images = []
    for kind in draw(st.lists(st.sampled_from(["noise", "flat", "stripes", "road"]), min_size=count, max_size=count)):
        if kind == "noise":
            image = rng.integers(0, 256, shape, dtype=np.uint8)
        elif kind == "flat":
            image = np.full(shape, rng.integers(0, 256, 3), np.uint8)
        elif kind == "stripes":
            image = np.zeros(shape, np.uint8)
            image[:, :: int(rng.integers(2, 20))] = 255
        else:
            image = np.full(shape, 90, np.uint8)
            for x0 in rng.uniform(0, SMALL.width, int(rng.integers(1, 4))):
                slope = rng.uniform(-1.5, 1.5)
                for y in range(SMALL.height // 2, SMALL.height):
                    x = int(x0 + slope * (y - SMALL.height))
                    image[y, max(x - 1, 0):max(x + 2, 0)] = (255, 255, 255)
        images.append(image)
    return images


@PROPERTY
@given(clip=frames())
def test_random_frames_through_the_pipeline_give_finite_telemetry(clip):
    pipeline = Pipeline(CONFIG, SMALL)
    for result in pipeline.results(frames_in_memory(clip, SMALL.fps)):
        assert result.mask.dtype == np.uint8 and result.mask.shape == pipeline.birdseye.work_size[::-1]
        finite_json(result.record.to_dict())


# config values around and beyond what the models allow, one or several keys at a time
CONFIG_VALUES = st.fixed_dictionaries({}, optional={
    "search.margin": st.integers(0, 400),
    "search.n_windows": st.integers(0, 60),
    "search.minpix": st.integers(0, 500),
    "search.base_margin": st.integers(0, 800),
    "search.look_ahead_margin": st.integers(0, 300),
    "search.min_fit_pixels": st.integers(0, 2000),
    "search.min_fit_span": st.integers(0, 800),
    "search.histogram_fraction": st.floats(0.0, 1.0),
    "threshold.sobel_kernel": st.integers(0, 9),
    "tracking.enabled": st.booleans(),
    "tracking.gate_chi2": st.floats(0.0, 1000.0),
    "tracking.max_lost_frames": st.integers(0, 50),
    "tracking.hold_frames": st.integers(0, 50),
    "tracking.rate_damping": st.floats(0.0, 1.0),
    "tracking.curvature_ratio": st.floats(0.5, 20.0),
    "perspective.work_scale": st.floats(0.0, 1.0),
    "perspective.xm_per_px": st.floats(0.0, 1.0),
})


@PROPERTY
@given(values=CONFIG_VALUES, clip=frames(count=2))
def test_config_values_either_fail_as_config_errors_or_run(values, clip):
    overrides = [f"{key}={str(value).lower() if isinstance(value, bool) else value}" for key, value in values.items()]
    try:
        config = load_config(DEFAULT_CONFIG, overrides)
    except ConfigError:  # a value the preset refuses, with the key's name: the project's own error
        config = None
    # a refused set counts for nothing: hypothesis draws until as many sets have run
    assume(config is not None)
    pipeline = Pipeline(config, SMALL)
    for result in pipeline.results(frames_in_memory(clip, SMALL.fps)):
        finite_json(result.record.to_dict())


@st.composite
def quads(draw) -> list[list[float]]:
    """A perspective src quad: a trapezoid-ish road region, top edge above the bottom one, each
    corner moved by up to a fifth of the image (reference size 1280x720)."""
    jitter = st.floats(-0.2, 0.2)
    top_y, bottom_y = draw(st.floats(380, 560)), draw(st.floats(620, 720))
    top_half, bottom_half = draw(st.floats(20, 300)), draw(st.floats(320, 640))
    corners = [(640 - top_half, top_y), (640 - bottom_half, bottom_y), (640 + bottom_half, bottom_y),
               (640 + top_half, top_y)]
    return [[x + draw(jitter) * 256, y + draw(jitter) * 40] for x, y in corners]


@PROPERTY
@given(src=quads(), clip=frames(count=2))
def test_random_quads_build_a_birdseye_that_runs(src, clip):
    override = "perspective.src=[" + ",".join(f"[{x:.2f},{y:.2f}]" for x, y in src) + "]"
    try:
        config = load_config(DEFAULT_CONFIG, [override])
    except ConfigError:  # a quad the perspective model refuses
        config = None
    assume(config is not None)
    pipeline = Pipeline(config, SMALL)
    assert all(math.isfinite(v) and v > 0 for v in (pipeline.birdseye.xm_per_px, pipeline.birdseye.ym_per_px))
    for result in pipeline.results(frames_in_memory(clip, SMALL.fps)):
        finite_json(result.record.to_dict())


COEFF = st.tuples(st.floats(-5e-3, 5e-3), st.floats(-3.0, 3.0), st.floats(-2000.0, 3000.0))


@settings(max_examples=200, deadline=None)
@given(left=COEFF, right=COEFF, vehicle_y=st.floats(0, 2000), ym=st.floats(1e-3, 1.0), xm=st.floats(1e-3, 1.0))
def test_any_pair_of_polynomials_measures_finite(left, right, vehicle_y, ym, xm):
    measured = measure_lane(np.array(left), np.array(right), (640.0, vehicle_y), 720, xm, ym)
    for name, value in vars(measured).items():
        assert math.isfinite(value), (name, value)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), noise=st.floats(0, 0.3), n_lines=st.integers(0, 4),
       steps=st.integers(1, 6))
def test_the_tracker_on_random_masks_reports_finite_lanes(seed, noise, n_lines, steps):
    rng = np.random.default_rng(seed)
    birdseye = Pipeline(CONFIG, SMALL).birdseye
    tracker = LaneTracker(birdseye, CONFIG.search, CONFIG.tracking, 25.0)
    shape = birdseye.work_size[::-1]
    for _ in range(steps):
        fits = [np.array([rng.uniform(-1e-3, 1e-3), rng.uniform(-1, 1), rng.uniform(-200, 1500)])
                for _ in range(n_lines)]
        mask = draw_lane_mask(shape, birdseye.work_scale, fits, rng=rng, noise=noise)
        lane = tracker.update(tracker.search(mask))
        assert 0.0 <= lane.confidence <= 1.0
        if lane.measurement is not None:
            assert all(math.isfinite(v) for v in vars(lane.measurement).values())
        for coeffs in (lane.left, lane.right):
            assert coeffs is None or np.isfinite(coeffs).all()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), density=st.floats(0, 1), margin=st.integers(1, 300))
def test_both_searches_take_any_mask(seed, density, margin):
    rng = np.random.default_rng(seed)
    mask = np.where(rng.random((90, 160)) < density, 255, 0).astype(np.uint8)
    config = CONFIG.search.model_copy(update={"margin": margin, "look_ahead_margin": margin})
    for result in (sliding_window_search(mask, 0.125, config, 720, 640.0),
                   look_ahead_search(mask, 0.125, config, np.array([0.0, 0.0, 400.0]), np.array([0.0, 0.0, 900.0]))):
        for side in ("left", "right"):
            fit = result.fit(side)
            assert fit is None or np.isfinite(fit.coeffs).all()


def test_the_calibrated_camera_scales_to_the_small_size():
    """The premise of the tests above: the preset's camera works at 160x90."""
    camera = CameraModel.load(CONFIG_DIR / "udacity_camera.json").scaled_to(SMALL.size)
    assert camera.size == SMALL.size

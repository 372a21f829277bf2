"""Rerun sink: a saved recording read back with Rerun's own reader, its size on a real clip, and
the no-display message (`live --serve` on loopback: tests/integration/test_live_serve.py)."""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys

import cv2
import numpy as np
import pytest
from lanetrack_cli.commands.common import add_input_argument
from lanetrack_cli.commands.rerun_options import add_rerun_options, rerun_sink_factory
from lanetrack_cli.errors import UserError

from lanetrack.config import DEFAULT_CONFIG, LanetrackConfig, load_config
from lanetrack.engine.loop import results, run
from lanetrack.engine.pipeline import Pipeline
from lanetrack.engine.runner import ParallelRunner
from lanetrack.errors import LanetrackError
from lanetrack.frame import Frame, FrameResult
from lanetrack.io.video import VideoInfo
from lanetrack.outputs.annotator import LaneAnnotator
from lanetrack.outputs.rerun_settings import RerunError
from lanetrack.outputs.rerun_sink import (
    EVENTS,
    FPS,
    INPUT,
    INPUT_IMAGE_SCALE,
    LANE,
    LANE_STATE,
    MASK,
    METRIC_PATHS,
    MINIMAP,
    OVERLAY,
    QUAD,
    RADIUS,
    TIMINGS,
    WARM_UP_TIMINGS,
    RerunSink,
    bilevel_png,
)
from lanetrack.sources.files import video_frames
from tests.support.paths import UDACITY_CLIP
from tests.support.rerun_recording import read_entity, static_entities
from tests.support.streams import free_port

SIZE = (1280, 720)
VIDEO_FPS = 25.0
BLANK = {0, 1, 2, *range(12, 20)}  # no lines: lane unknown at the start, lost and recovered later
N_FRAMES = 26
REAL_FRAMES = 40
MAX_KIB_PER_FRAME = 150
STOP_TIMEOUT_S = 20
PER_FRAME = [INPUT, LANE, OVERLAY, MASK, MINIMAP, RADIUS, FPS, LANE_STATE, *METRIC_PATHS.values()]


def road(pipeline: Pipeline, index: int) -> np.ndarray:
    """A synthetic dashcam frame: two white lines on the road plane, seen through the camera."""
    image = np.full((SIZE[1], SIZE[0], 3), 80, np.uint8)
    if index in BLANK:
        return image
    y = np.linspace(0, SIZE[1], 40)
    for center in (320, 960):
        x = center + 4 * np.sin(index / 5) + 1e-4 * (y - SIZE[1]) ** 2
        outline = np.vstack([np.column_stack([x - 12, y]), np.column_stack([x + 12, y])[::-1]])
        points = pipeline.birdseye.canvas_to_input(outline)
        cv2.fillPoly(image, [np.round(points).astype(np.int32)], (255, 255, 255))
    return image


def pipeline_for(config: LanetrackConfig) -> tuple[Pipeline, LaneAnnotator]:
    pipeline = Pipeline(config, VideoInfo(*SIZE, VIDEO_FPS, N_FRAMES))
    return pipeline, LaneAnnotator(config, pipeline.birdseye)


@pytest.fixture(scope="module")
def engine() -> tuple[Pipeline, LaneAnnotator]:
    """The pipeline of the synthetic clip and its annotator."""
    return pipeline_for(load_config(DEFAULT_CONFIG))


def drawn(engine: tuple[Pipeline, LaneAnnotator], indices: range) -> list[FrameResult]:
    """The drawn results of these frames of the synthetic clip (the pipeline starts afresh)."""
    pipeline, annotator = engine
    pipeline.reset()
    annotator.reset()
    frames = [Frame(i, i / VIDEO_FPS, road(pipeline, i), 0.0) for i in indices]
    return list(results(frames, pipeline, annotator, needs=frozenset({"annotated", "minimap"})))


def rerun_sink(engine: tuple[Pipeline, LaneAnnotator], **options) -> RerunSink:
    return RerunSink(engine[0].config, engine[0].birdseye, **options)


@pytest.fixture(scope="module")
def recording(engine, tmp_path_factory):
    """A saved recording of the synthetic clip, with the results and telemetry that went in."""
    path = tmp_path_factory.mktemp("rrd") / "clip.rrd"
    results = drawn(engine, range(N_FRAMES))
    records = [r.record.to_dict() for r in results]
    with rerun_sink(engine, save=path, recording_name="synthetic") as sink:
        for result in results:
            sink.write(result)
    assert sink.final_path == path and sink.frames_logged == N_FRAMES
    return path, results, records


def test_every_entity_has_one_row_per_frame(recording):
    path, _, _ = recording
    for entity in PER_FRAME:
        assert read_entity(path, f"/{entity}")["frame"] == list(range(N_FRAMES)), entity
    # the first frame's stage times (warm-up) apart, so they do not squash the stage-ms plot
    assert read_entity(path, f"/{WARM_UP_TIMINGS}")["frame"] == [0]
    assert read_entity(path, f"/{TIMINGS}")["frame"] == list(range(1, N_FRAMES))
    assert {f"/{QUAD}", f"/{INPUT}"} <= static_entities(path)  # the quad, and the input's scale


def test_series_equal_the_telemetry(recording):
    path, _, records = recording
    offset = read_entity(path, f"/{METRIC_PATHS['offset_m']}")
    for frame, values, cleared in zip(offset["frame"], offset["Scalars:scalars"], offset["Clear:is_recursive"]):
        expected = records[frame]["offset_m"]
        assert (values, cleared) == (([expected], None) if expected is not None else (None, [False])), frame
    assert any(r["offset_m"] is None for r in records) and any(r["offset_m"] is not None for r in records)
    radius = read_entity(path, f"/{RADIUS}")["Scalars:scalars"]
    known = [i for i, r in enumerate(records) if r["radius_m"] is not None]
    assert [radius[i] for i in known] == [
        [records[i]["radius_m"], records[i]["left_radius_m"], records[i]["right_radius_m"]] for i in known]
    timings = read_entity(path, f"/{TIMINGS}")["Scalars:scalars"]
    assert timings[4] == list(records[5]["timings_ms"].values())  # from frame 1 on
    lane = read_entity(path, f"/{LANE_STATE}")["Scalars:scalars"]
    assert lane == [[r["lane_index"], {"left": -1.0, "right": 1.0, None: 0.0}[r["departure"]]] for r in records]


def test_events_are_logged_as_text(recording):
    path, _, records = recording
    events = read_entity(path, f"/{EVENTS}")
    expected = [(r["frame"], e) for r in records for e in r["events"]]
    assert [(frame, text) for frame, [text] in zip(events["frame"], events["TextLog:text"])] == expected
    assert {"left line lost", "left line recovered"} <= {text for _, text in expected}
    assert {level for [level] in events["TextLog:level"]} == {"WARN", "INFO"}


def test_images_decode_to_what_the_pipeline_produced(recording):
    path, results, _ = recording
    frame = 5
    [mask_png] = read_entity(path, f"/{MASK}")["EncodedImage:blob"][frame]
    mask = cv2.imdecode(np.array(mask_png, np.uint8), cv2.IMREAD_GRAYSCALE)
    np.testing.assert_array_equal(mask, results[frame].mask)  # 1-bit PNG: exact
    [jpeg] = read_entity(path, f"/{INPUT}")["EncodedImage:blob"][frame]
    image = cv2.imdecode(np.array(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (round(SIZE[1] * INPUT_IMAGE_SCALE), round(SIZE[0] * INPUT_IMAGE_SCALE), 3)
    lane = read_entity(path, f"/{LANE}")["LineStrips2D:strips"]
    left = np.array(lane[frame][0])
    known = [(x, y) for x, y in zip(results[frame].left_x, results[frame].rows) if x is not None]
    np.testing.assert_allclose(left, known, atol=1e-3)  # the telemetry's boundary, in input pixels
    assert lane[0] == []  # no lane, no stale lines


@pytest.mark.parametrize("width", [640, 13])  # a row of 13 pixels ends in a partial byte
def test_bilevel_png_decodes_to_the_mask(width):
    mask = np.where(np.random.default_rng(width).random((7, width)) < 0.3, 255, 0).astype(np.uint8)
    decoded = cv2.imdecode(np.frombuffer(bilevel_png(mask), np.uint8), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(decoded, mask)


def test_rerun_verifies_the_file(recording):
    path, _, _ = recording
    check = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(path)],
                           check=False, capture_output=True, text=True, timeout=STOP_TIMEOUT_S)
    assert check.returncode == 0, check.stderr


@pytest.mark.parametrize("error, left", [(ValueError, None), (KeyboardInterrupt, "clip.partial.rrd")])
def test_a_failed_run_leaves_no_file_under_the_final_name(engine, tmp_path, error, left):
    [result] = drawn(engine, range(4, 5))
    with pytest.raises(error), rerun_sink(engine, save=tmp_path / "clip.rrd") as sink:
        sink.write(result)
        raise error
    assert [p.name for p in tmp_path.iterdir()] == ([left] if left else [])


def test_a_busy_port_is_refused_before_anything_starts_and_leaves_no_file(engine, tmp_path):
    with socket.socket() as busy:
        busy.bind(("", 0))
        busy.listen()
        web_port = busy.getsockname()[1]
        with pytest.raises(RerunError, match=rf"port {web_port} \(--web-port\) is already in use"):
            rerun_sink(engine, save=tmp_path / "clip.rrd", serve=True, port=free_port(), web_port=web_port)
    assert list(tmp_path.iterdir()) == []
    assert issubclass(RerunError, LanetrackError)


def test_minimap_is_logged_when_the_overlay_has_it_off(tmp_path):
    engine = pipeline_for(load_config(DEFAULT_CONFIG, ["overlay.minimap=false"]))
    results = drawn(engine, range(3))  # the Rerun sink's needs: the loop draws the mini-map for it
    assert all(r.minimap is not None for r in results)
    with rerun_sink(engine, save=tmp_path / "off.rrd") as sink:
        for result in results:
            sink.write(result)
    assert read_entity(tmp_path / "off.rrd", f"/{MINIMAP}")["frame"] == [0, 1, 2]


@pytest.mark.slow
@pytest.mark.skipif(not UDACITY_CLIP.is_file(), reason=f"real clip not present: {UDACITY_CLIP}")
def test_real_clip_stays_under_the_size_budget(tmp_path):
    path = tmp_path / "real.rrd"
    config = load_config(DEFAULT_CONFIG)
    info, frames = video_frames(UDACITY_CLIP, limit=REAL_FRAMES)
    pipeline = Pipeline(config, info)
    annotator = LaneAnnotator(config, pipeline.birdseye)
    with ParallelRunner(pipeline) as runner:
        summary = run(frames, runner, [RerunSink(config, pipeline.birdseye, save=path)], annotator=annotator)
    assert summary.frames == REAL_FRAMES
    assert path.stat().st_size / REAL_FRAMES / 1024 < MAX_KIB_PER_FRAME


def rerun_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_input_argument(parser)
    add_rerun_options(parser)
    parser.add_argument("--overwrite", action="store_true")
    return parser.parse_args(["clip.mp4", *argv])


@pytest.fixture
def headless(monkeypatch):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


def test_live_without_display_says_what_to_do(headless):
    with pytest.raises(UserError, match="--serve.*--save"):
        rerun_sink_factory(rerun_args(), spawn_by_default=True)


def test_headless_save_records_only_and_process_needs_a_flag(engine, headless, tmp_path):
    open_sink = rerun_sink_factory(rerun_args("--save", str(tmp_path / "a.rrd")), spawn_by_default=True)
    sink = open_sink(engine[0].config, engine[0].birdseye)
    assert sink.save_path == tmp_path / "a.rrd" and not (sink.spawn or sink.serve or sink.connect)
    assert rerun_sink_factory(rerun_args()) is None

"""Stream each `FrameResult` to the Rerun viewer (a `lanetrack.outputs.sinks.Sink`): the images of every stage, the lane as geometry,
the telemetry as time series and the tracker's events as a text log. The only module that
imports `rerun`.

Entity paths (stable, so a saved .rrd and a live session look the same):
- `input/image` the input frame (quarter size unless raw; a static scale maps it back to input
  pixels), `input/lane` the boundaries and `input/quad` the perspective quad, in input pixels;
- `overlay` the annotated frame (half size unless raw, scaled back the same way); `mask` the threshold mask; `minimap` the bird's-eye search view;
- `metrics/*` and `timings_ms` time series with the telemetry's (rounded) values (`metrics/latency_ms`
  also with its running p50/p95/max); `events` text.

Frames go on a `frame` sequence timeline and a `video_time` duration timeline. Encoding and
logging run on a write-behind thread (cv2 releases the GIL while encoding), so the frame loop
only pays for a queue put; the queue is bounded so a slow viewer slows the loop, not memory.
"""

from __future__ import annotations

import struct
import time
import zlib
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from lanetrack.config import LanetrackConfig, PerspectiveConfig
from lanetrack.frame import STAGES, FrameRecord, FrameResult
from lanetrack.geometry.birdseye import Birdseye
from lanetrack.io.files import OutputFile, WriteBehind
from lanetrack.io.signals import finalizing
from lanetrack.outputs.annotator import LEFT_COLOR, RIGHT_COLOR, STRAIGHT_RADIUS_M
from lanetrack.outputs.rerun_settings import (
    ALL_INTERFACES,
    DEFAULT_GRPC_PORT,
    DEFAULT_WEB_PORT,
    JPEG_QUALITY,
    LOOPBACK,
    VIEWER_MEMORY_LIMIT,
    RerunError,
    check_port_free,
    check_viewer_reachable,
    grpc_url,
    web_viewer_url,
)
from lanetrack.outputs.sinks import Drawing, Sink

APPLICATION_ID = "lanetrack"
# Compressed images are sent smaller than the frame: JPEG encoding is most of the logging cost.
INPUT_IMAGE_SCALE = 0.25  # the input frame is the backdrop of the lane geometry (secondary view)
OVERLAY_IMAGE_SCALE = 0.5
SERIES_BATCH_FRAMES = 10  # time series go out as columns every this many frames (0.4 s at 25 fps)
QUAD_EDGE_SAMPLES = 16  # points per quad edge, so the edges bend with the lens
FLUSH_TIMEOUT_S = 30.0  # a viewer that stopped reading must not hold the run forever
LINE_RADIUS_PX = 2.0
QUAD_COLOR = (255, 200, 0)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_BILEVEL_HEADER = (1, 0, 0, 0, 0)  # bit depth 1, grayscale, deflate, filter method 0, no interlace
PNG_ROW_UNFILTERED = 0  # each row's filter-type byte: the bits are sent as they are
MASK_ZLIB_LEVEL = 1  # the packed mask is mostly zero bytes: level 1 is 3x faster than 6 for 1.4x the size
WARN_WORDS = ("lost", "restarted", "departure warning")
SIDES = ("left", "right")
CLEAR = rr.Clear(recursive=False)  # gaps a series (built once: it is logged on every frame without a lane)
# Per-frame components built here straight as Arrow, constant ones once: EncodedImage's own conversion
# copies the bytes twice, LineStrips2D converts each strip on its own.
BLOB_TYPE = rr.components.BlobBatch(b"").as_arrow_array().type
BLOB = rr.EncodedImage.descriptor_blob()
STRIPS_TYPE = rr.components.LineStrip2DBatch([]).as_arrow_array().type
STRIPS = rr.LineStrips2D.descriptor_strips()
JPEG, PNG = (rr.components.MediaTypeBatch(media).described(rr.EncodedImage.descriptor_media_type())
             for media in ("image/jpeg", "image/png"))

INPUT, LANE, QUAD = "input/image", "input/lane", "input/quad"
OVERLAY, MASK, MINIMAP, EVENTS = "overlay", "mask", "minimap", "events"
RADIUS, TIMINGS, FPS, LATENCY = "metrics/radius_m", "timings_ms", "metrics/fps", "metrics/latency_ms"
RADIUS_SERIES = ("lane", "left", "right")
LATENCY_SERIES = ("latency", "p50", "p95", "max")  # the frame's, then over the last LATENCY_WINDOW_FRAMES
LATENCY_WINDOW_FRAMES = 250
LANE_STATE = "metrics/lane"  # lane_index and the departure warning (-1 left, +1 right, 0 none)
LANE_SERIES = ("lane_index", "departure")
DEPARTURE_VALUES = {"left": -1.0, "right": 1.0, None: 0.0}
# The first frame's stage times (warm-up: caches, allocations) would squash the stage-ms plot.
WARM_UP_TIMINGS = "warm_up/timings_ms"
SCALAR_FIELDS = ("curvature_1pm", "offset_m", "lane_width_m", "confidence")
METRIC_PATHS = {name: f"metrics/{name}" for name in SCALAR_FIELDS}  # one entity per telemetry field


def _rgb(bgr: tuple[int, int, int]) -> tuple[int, int, int]:
    return bgr[2], bgr[1], bgr[0]


def blueprint() -> rrb.Blueprint:
    """Overlay large (input with geometry in a tab), mini-map and mask beside it, series below."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Tabs(rrb.Spatial2DView(origin=OVERLAY, name="Overlay"),
                         rrb.Spatial2DView(origin="input", name="Input + lane geometry")),
                rrb.Vertical(rrb.Spatial2DView(origin=MINIMAP, name="Mini-map"),
                             rrb.Spatial2DView(origin=MASK, name="Threshold mask")),
                column_shares=[3, 1],
            ),
            rrb.Horizontal(
                rrb.Grid(
                    rrb.TimeSeriesView(origin=RADIUS, name="Radius (m)",
                                       axis_y=rrb.ScalarAxis(range=(0, STRAIGHT_RADIUS_M))),
                    rrb.TimeSeriesView(origin=METRIC_PATHS["curvature_1pm"], name="Curvature (1/m)"),
                    rrb.TimeSeriesView(contents=[METRIC_PATHS["offset_m"], METRIC_PATHS["lane_width_m"]],
                                       name="Offset, lane width (m)"),
                    rrb.TimeSeriesView(origin=METRIC_PATHS["confidence"], name="Confidence",
                                       axis_y=rrb.ScalarAxis(range=(0, 1))),
                    rrb.TimeSeriesView(origin=LANE_STATE, name="Lane index, departure (-1 left, +1 right)"),
                    rrb.Tabs(rrb.TimeSeriesView(origin=TIMINGS, name="Stage ms"),
                             rrb.TimeSeriesView(origin=LATENCY, name="Latency ms"),
                             rrb.TimeSeriesView(origin=FPS, name="FPS")),
                ),
                rrb.TextLogView(origin=EVENTS, name="Events"),
                column_shares=[3, 2],  # the events' messages need the width
            ),
            row_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def perspective_quad(birdseye: Birdseye, perspective: PerspectiveConfig) -> np.ndarray:
    """The perspective quad as a closed polyline in input pixels (through the lens)."""
    corners = np.array(perspective.dst, np.float64)
    edges = [np.linspace(a, b, QUAD_EDGE_SAMPLES, endpoint=False)
             for a, b in zip(corners, np.roll(corners, -1, axis=0))]
    canvas = np.vstack([*edges, corners[:1]])
    return birdseye.canvas_to_input(canvas)


def _shrink(image: np.ndarray, scale: float) -> np.ndarray:
    """Downsize by a power of two in one bilinear resize: at half size that is the mean of each 2x2
    block (exactly OpenCV's area resize, as fast), at a quarter the mean of the central 2x2 of each
    4x4 block, which reads half the rows: 0.4 ms at 720p instead of 0.8 for two halving steps,
    37.8 dB from the area mean on the real clip, fine for the input view's backdrop."""
    if scale == 1.0:
        return image
    return cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def bilevel_png(mask: np.ndarray) -> bytes:
    """A mask as a 1-bit grayscale PNG (nonzero pixels white). Written here, not by OpenCV, whose
    bilevel PNG costs 0.6 ms at 640x360: numpy packs the bits, zlib deflates them (0.15 ms)."""
    height, width = mask.shape
    rows = np.full((height, 1 + (width + 7) // 8), PNG_ROW_UNFILTERED, np.uint8)
    rows[:, 1:] = np.packbits(mask, axis=1)
    header = struct.pack(">II5B", width, height, *PNG_BILEVEL_HEADER)
    return b"".join((PNG_SIGNATURE, _png_chunk(b"IHDR", header),
                     _png_chunk(b"IDAT", zlib.compress(rows.tobytes(), MASK_ZLIB_LEVEL)), _png_chunk(b"IEND", b"")))


def _encoded_image(data: bytes | np.ndarray, media_type: rr.DescribedComponentBatch) -> list[rr.DescribedComponentBatch]:
    """The components of an `rr.EncodedImage` of `data` (the bytes go to Arrow without a copy)."""
    values = pa.array(np.frombuffer(data, np.uint8))
    blob = pa.ListArray.from_arrays(pa.array([0, len(values)], pa.int32()), values, type=BLOB_TYPE)
    return [rr.components.BlobBatch(blob).described(BLOB), media_type]


def _nanoseconds(seconds: tuple[float, ...]) -> np.ndarray:
    """Times rounded to nanoseconds as `set_time` rounds them, as an array: TimeColumn converts
    a sequence of seconds one element at a time (a third of the cost of a series flush)."""
    return np.round(np.array(seconds) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def _strip(rows: np.ndarray, xs: list[float | None]) -> np.ndarray:
    """The known points of one boundary (None becomes NaN in the array, then is dropped)."""
    x = np.array(xs, np.float32)
    known = ~np.isnan(x)
    return np.column_stack([x[known], rows[known]]).astype(np.float32)


def _lane_style(present: tuple[int, ...]) -> rr.LineStrips2D:
    return rr.LineStrips2D.from_fields(radii=LINE_RADIUS_PX, labels=[SIDES[i] for i in present],
                                       colors=[_rgb((LEFT_COLOR, RIGHT_COLOR)[i]) for i in present])


def _line_strips(strips: list[np.ndarray]) -> rr.DescribedComponentBatch:
    """The strips component of an `rr.LineStrips2D`, as one Arrow array (the lane's log call
    0.2 -> 0.13 ms)."""
    points = pa.array(np.concatenate([np.empty((0, 2), np.float32), *strips]).reshape(-1))
    offsets = pa.array(np.cumsum([0, *map(len, strips)], dtype=np.int32))
    inner = pa.FixedSizeListArray.from_arrays(points, type=STRIPS_TYPE.value_type)
    return rr.components.LineStrip2DBatch(pa.ListArray.from_arrays(offsets, inner, type=STRIPS_TYPE)).described(STRIPS)


# Colors, labels and radius of the lane strips by which sides are present, built once (half the
# cost of building the archetype each frame).
LANE_STYLES: dict[tuple[int, ...], rr.LineStrips2D] = {present: _lane_style(present)
                                                        for present in ((), (0,), (1,), (0, 1))}


class RerunSink(Sink):
    """Send a video's frame results to Rerun, in the geometry of `birdseye` (the pipeline's). It
    needs the mini-map drawn for every frame, even when the overlay has it off, and with
    `overlay` the annotated frame too (`needs`: the run loop draws them).

    Outputs can be combined: `save` an .rrd (written like the other outputs: a temporary file
    renamed when complete, `.partial.rrd` after Ctrl+C) and at most one live target, `spawn` a desktop
    viewer (its memory capped by `memory_limit`), `serve` a gRPC stream plus the web viewer
    (`url` is then the page to open; the stream's buffer is capped by `memory_limit` too), or
    `connect` to a running viewer. Closing flushes everything and disconnects; after a clean run
    it first calls `linger(self)` (the command line keeps a --serve stream up there until Ctrl+C).
    """

    recording: rr.RecordingStream  # from `open` on
    _writer: WriteBehind

    def __init__(self, config: LanetrackConfig, birdseye: Birdseye, *, overlay: bool = True,
                 save: Path | str | None = None,
                 spawn: bool = False, serve: bool = False, connect: str | None = None,
                 port: int = DEFAULT_GRPC_PORT, web_port: int = DEFAULT_WEB_PORT,
                 memory_limit: str = VIEWER_MEMORY_LIMIT, jpeg_quality: int = JPEG_QUALITY,
                 raw_images: bool = False, recording_name: str | None = None, overwrite: bool = False,
                 linger: Callable[[RerunSink], None] | None = None, bind: str = LOOPBACK) -> None:
        if spawn + serve + (connect is not None) > 1:
            raise ValueError("choose one of spawn, serve and connect")
        if not (save or spawn or serve or connect):
            raise ValueError("no Rerun output: give save, spawn, serve or connect")
        if serve:  # rerun-sdk would announce a stream that is not there and fail at the end
            check_port_free(bind, port, "--port")
            check_port_free(ALL_INTERFACES, web_port, "--web-port")  # rerun-sdk's web server binds them all
        if connect is not None:
            check_viewer_reachable(connect)
        self.config, self.birdseye, self.linger = config, birdseye, linger
        self.needs: frozenset[Drawing] = frozenset({"annotated", "minimap"} if overlay else {"minimap"})
        self.bind = bind
        self.save_path = Path(save) if save else None
        self._output = OutputFile(self.save_path, overwrite=overwrite) if self.save_path else None
        self._tmp = self._output.tmp if self._output else None
        self.final_path: Path | None = None
        self.spawn, self.serve, self.connect = spawn, serve, connect
        self.port, self.web_port, self.memory_limit = port, web_port, memory_limit
        self.jpeg_quality, self.raw_images = jpeg_quality, raw_images
        self.recording_name = recording_name
        self.url = web_viewer_url(port, web_port) if serve else None
        self.frames_logged = 0
        self.log_cpu_ms: list[float] = []  # CPU the write-behind thread spent on each frame
        self._series_frames: dict[str, list] = {}  # entity -> buffered (frame, time, values)
        self._buffered_frames = 0
        self._latencies_ms: deque[float] = deque(maxlen=LATENCY_WINDOW_FRAMES)

    def _sinks(self) -> list[Any]:
        sinks: list[Any] = [rr.FileSink(self._tmp)] if self._tmp else []
        if self.spawn:
            rr.spawn(port=self.port, connect=False, memory_limit=self.memory_limit, hide_welcome_screen=True)
            sinks.append(rr.GrpcSink(grpc_url(self.port)))
        if self.connect:
            sinks.append(rr.GrpcSink(self.connect))
        if self.serve:
            sinks.append(rr.GrpcServerSink(bind_ip=self.bind, port=self.port, server_memory_limit=self.memory_limit))
        return sinks

    def open(self) -> None:
        rec = rr.RecordingStream(APPLICATION_ID)
        try:
            rec.set_sinks(*self._sinks())
            if self.serve:
                rr.serve_web_viewer(web_port=self.web_port, open_browser=False, connect_to=grpc_url(self.port))
            if self.recording_name:
                rec.send_recording_name(self.recording_name)
            rec.send_blueprint(blueprint())
            self.recording = rec
            self._log_static()
        except BaseException as exc:  # nothing half-started stays behind: no stream, no temporary .rrd
            rec.disconnect()
            if self._output:
                self._output.finish(type(exc), 0)
            if isinstance(exc, Exception):
                raise RerunError(f"could not start the Rerun output: {exc}") from exc
            raise
        self._writer = WriteBehind(self._log_timed, name="lanetrack-rerun")

    def _log_static(self) -> None:
        rec = self.recording
        for path, scale in ((INPUT, INPUT_IMAGE_SCALE), (OVERLAY, OVERLAY_IMAGE_SCALE)):
            shown = 1.0 if self.raw_images else scale
            rec.log(path, rr.Transform3D(scale=[1 / shown, 1 / shown, 1]), static=True)
        rec.log(QUAD, rr.LineStrips2D([perspective_quad(self.birdseye, self.config.perspective)], colors=[QUAD_COLOR],
                                      labels=["perspective quad"], radii=LINE_RADIUS_PX / 2), static=True)
        rec.log(RADIUS, rr.SeriesLines(names=list(RADIUS_SERIES)), static=True)
        rec.log(TIMINGS, rr.SeriesLines(names=list(STAGES)), static=True)
        rec.log(LATENCY, rr.SeriesLines(names=list(LATENCY_SERIES)), static=True)
        rec.log(WARM_UP_TIMINGS, rr.SeriesLines(names=list(STAGES)), static=True)
        rec.log(LANE_STATE, rr.SeriesLines(names=list(LANE_SERIES)), static=True)
        for name, path in METRIC_PATHS.items():
            rec.log(path, rr.SeriesLines(names=name), static=True)

    def write(self, result: FrameResult) -> None:
        """Queue one frame (its series are its telemetry record's values)."""
        if (error := self._writer.error) is not None:
            raise RerunError(f"Rerun logging failed: {error}") from error
        self._writer.put(result)

    def _log_timed(self, result: FrameResult) -> None:
        """Log one queued frame on the write-behind thread, keeping the CPU it took."""
        started = time.thread_time()
        try:
            self._log_now(result, result.record)
        finally:
            self.log_cpu_ms.append((time.thread_time() - started) * 1e3)

    def _log_now(self, result: FrameResult, record: FrameRecord) -> None:
        rec = self.recording
        rec.set_time("frame", sequence=result.index)
        rec.set_time("video_time", duration=result.time_s)
        rec.log(INPUT, self._color(result.frame, INPUT_IMAGE_SCALE))
        if result.annotated is not None:
            rec.log(OVERLAY, self._color(result.annotated, OVERLAY_IMAGE_SCALE))
        rec.log(MASK, self._mask(result.mask))
        if result.minimap is not None:
            rec.log(MINIMAP, self._color(result.minimap))
        strips = [_strip(result.rows, xs) for xs in (result.left_x, result.right_x)]
        present = tuple(i for i, strip in enumerate(strips) if len(strip) > 1)
        rec.log(LANE, [_line_strips([strips[i] for i in present])], LANE_STYLES[present])
        series: dict[str, list[float | None]] = {
            RADIUS: [record.radius_m, record.left_radius_m, record.right_radius_m],
            WARM_UP_TIMINGS if self.frames_logged == 0 else TIMINGS: [record.timings_ms.get(stage) for stage in STAGES],
            FPS: [result.fps],
            LATENCY: self._latency_series(record.latency_ms),
            LANE_STATE: [record.lane_index, DEPARTURE_VALUES[record.departure]],
            **{path: [getattr(record, name)] for name, path in METRIC_PATHS.items()},
        }
        for path, values in series.items():
            self._add_scalars(path, result.index, result.time_s, values)
        self._buffered_frames += 1
        if self._buffered_frames >= SERIES_BATCH_FRAMES:
            self._flush_series()
        for event in record.events:
            level = rr.TextLogLevel.WARN if any(w in event for w in WARN_WORDS) else rr.TextLogLevel.INFO
            rec.log(EVENTS, rr.TextLog(event, level=level))
        self.frames_logged += 1

    def _latency_series(self, latency_ms: float | None) -> list[float | None]:
        """This frame's latency, and the p50, p95 and max of the last LATENCY_WINDOW_FRAMES."""
        if latency_ms is None:
            return [None] * len(LATENCY_SERIES)
        self._latencies_ms.append(latency_ms)
        p50, p95 = np.percentile(self._latencies_ms, [50, 95])
        return [latency_ms, float(p50), float(p95), max(self._latencies_ms)]

    def _add_scalars(self, path: str, index: int, time_s: float, values: list[float | None]) -> None:
        """Buffer one frame of a series (NaN where one value is unknown); a frame where all are
        unknown is logged at once as a Clear, which gaps the plot."""
        if all(v is None for v in values):
            self.recording.log(path, CLEAR)
            return
        frames = self._series_frames.setdefault(path, [])
        frames.append((index, time_s, [np.nan if v is None else v for v in values]))

    def _flush_series(self) -> None:
        """Send the buffered series as columns: one call per entity instead of one per frame."""
        for path, rows in self._series_frames.items():
            if rows:
                indexes, times, values = zip(*rows)
                self.recording.send_columns(
                    path,
                    indexes=[rr.TimeColumn("frame", sequence=np.array(indexes)),
                             rr.TimeColumn("video_time", duration=_nanoseconds(times))],
                    columns=rr.Scalars.columns(scalars=np.array(values, np.float64)),
                )
        self._series_frames, self._buffered_frames = {}, 0

    def _jpeg(self, image: np.ndarray) -> list[rr.DescribedComponentBatch]:
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return _encoded_image(data, JPEG)

    def _color(self, image: np.ndarray, scale: float = 1.0) -> rr.Image | list[rr.DescribedComponentBatch]:
        """Raw at full size on request, else a JPEG at `scale` (a static transform scales it back)."""
        if self.raw_images:
            return rr.Image(image, color_model="BGR")
        return self._jpeg(_shrink(image, scale))

    def _mask(self, mask: np.ndarray) -> rr.Image | list[rr.DescribedComponentBatch]:
        """A 0/255 mask as a 1-bit PNG (about 2 KB, exact), or raw 8-bit on request."""
        if self.raw_images:
            return rr.Image(mask, color_model="L")
        return _encoded_image(bilevel_png(mask), PNG)

    def close(self, failure: type[BaseException] | None = None) -> None:
        if failure is None and self.linger is not None and self._writer.error is None:
            self.linger(self)
        with finalizing():
            self._writer.close()
            error = self._writer.error
            if error is None:
                self._flush_series()
            severed: RuntimeError | None = None
            try:
                self.recording.flush(timeout_sec=FLUSH_TIMEOUT_S)
            except RuntimeError as exc:  # a viewer that went away: the .rrd is still whole
                severed = exc
            self.recording.disconnect()
            ended_by = failure or (type(error) if error is not None else None)
            if self._output:
                self.final_path = self._output.finish(ended_by, self.frames_logged)
        if error is not None and failure is None:
            raise RerunError(f"Rerun logging failed: {error}") from error
        if severed is not None and failure is None:
            raise RerunError(f"the Rerun stream failed: {str(severed).splitlines()[0]}") from None

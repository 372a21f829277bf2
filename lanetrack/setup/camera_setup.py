"""A new camera's preset from its own video: sampled frames -> road geometry -> perspective preset.

`measure_setup` runs lanetrack.setup.road_geometry over frames sampled across a video, chooses the source
quad and the scales and says how sure it is; `preset_toml` writes the result as a commented preset
that `lanetrack process --config` uses as it is; `preview_image` draws what was found.

The scales: `xm_per_px` is the lane width over the dst rectangle's width. `ym_per_px` is derived
from the calibration when there is one (left unset in the preset, derived when it loads, as for
the Udacity preset); otherwise it is estimated from the period of a dashed boundary in the
bird's-eye view (the preset says which), and failing that from an assumed focal length of
max(width, height) px (`CameraModel.ideal`'s), which the preset flags as a guess.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lanetrack.config import HoughConfig, LanetrackConfig, PerspectiveConfig
from lanetrack.geometry.birdseye import build_birdseye, derive_ym_per_px
from lanetrack.geometry.camera import CameraModel
from lanetrack.setup import road_geometry as rg
from lanetrack.stages.hough_lines import brightness, frame_lines

SAMPLE_FRAMES = 60
MIN_SAMPLED_FRAMES = 8
MIN_SEGMENTS = 20  # over all sampled frames, before any is called a lane line
NEAR_BAND = 0.4  # boundaries are taken from segments below this fraction of the way from horizon to hood
DEFAULT_DASH_PERIOD_M = 12.0  # 3 m dash + 9 m gap (10 ft + 30 ft on US highways is 12.2 m)
DST_PERSPECTIVE = PerspectiveConfig()  # dst rectangle, canvas size and work scale of the default preset
PREVIEW_HEIGHT = 540
INLIER_COLOR, OUTLIER_COLOR = (0, 255, 0), (0, 0, 200)  # BGR, the preview's segments
HORIZON_COLOR, HOOD_COLOR, QUAD_COLOR = (255, 255, 0), (255, 0, 255), (0, 255, 255)
LEGEND = (  # what the preview's colours mean, in its strip below the pictures
    (INLIER_COLOR, "lane-line segments"), (OUTLIER_COLOR, "other segments"),
    (HORIZON_COLOR, "horizon and vanishing point"), (HOOD_COLOR, "top of the hood"),
    (QUAD_COLOR, "quad: what the bird's-eye view (right) shows"),
    (None, "right: on a straight road the lane must run straight up, its width the same top to bottom"),
)
LEGEND_FONT, LEGEND_SCALE, LEGEND_LINE_PX = cv2.FONT_HERSHEY_SIMPLEX, 0.5, 24
MIN_MEASURED_SHARE = 0.5  # below this share of measured frames a run warns that its preset may not fit


@dataclass(frozen=True)
class SetupResult:
    """What `measure_setup` found, in the undistorted frame's pixels (see road_geometry)."""

    size: tuple[int, int]
    frames: int  # sampled
    vanishing: rg.VanishingPoint
    vanishing_fallback: str | None  # why the Hough detector's lines gave the point (None: RANSAC did)
    pitch_deg: float
    yaw_deg: float
    focal_px: float
    focal_assumed: bool
    hood_top: int
    boundaries: rg.Boundaries
    perspective: PerspectiveConfig
    ym_source: str  # how ym_per_px was found, in words
    ym_per_px: float
    confidence: float
    preview_index: int  # the sampled frame shown: a straight stretch with many lane segments
    preview_frame: np.ndarray  # that frame, undistorted
    preview_segments: np.ndarray
    preview_inliers: np.ndarray

    @property
    def lane_width_px(self) -> float:
        return self.boundaries.right_x - self.boundaries.left_x


def sample_indices(frame_count: int, samples: int = SAMPLE_FRAMES) -> list[int]:
    """Frame indices spread evenly over the video (all of them when it is short)."""
    if frame_count <= samples:
        return list(range(frame_count))
    return sorted({round(i * (frame_count - 1) / (samples - 1)) for i in range(samples)})


def measure_setup(frames: list[np.ndarray], camera: CameraModel, *, lane_width_m: float = 3.7,
                  dash_period_m: float = DEFAULT_DASH_PERIOD_M, seed: int = 0,
                  vanishing_point: tuple[float, float] | None = None) -> SetupResult:
    """Road geometry and a perspective preset from frames (BGR, input size) of one camera;
    `vanishing_point` (undistorted px) given, it is taken instead of the frames' own.

    Raises road_geometry.RoadGeometryError, with the reason, when the frames cannot be set up.
    """
    if len(frames) < MIN_SAMPLED_FRAMES:
        raise rg.RoadGeometryError(
            f"need at least {MIN_SAMPLED_FRAMES} frames of a moving car to tell road from hood, got"
            f" {len(frames)}{' (a still image?)' if len(frames) == 1 else ''}")
    size = camera.size
    w, h = size
    if not camera.is_ideal:
        maps = camera.undistort_maps()
        frames = [cv2.remap(f, *maps, cv2.INTER_LINEAR) for f in frames]
    grays = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames]
    hood = rg.hood_top_row(grays)
    segments = [rg.lane_segments(brightness(f), hood) for f in frames]
    total = sum(len(s) for s in segments)
    if total < MIN_SEGMENTS:
        raise rg.RoadGeometryError(f"no lane lines found: {total} line segments in {len(frames)} sampled frames")
    fallback: str | None
    if vanishing_point is not None:
        per_frame, fallback = _given_vanishing_point(vanishing_point, len(frames), size)
        vanishing = rg.VanishingPoint(*vanishing_point, len(frames), len(frames), (0.0, 0.0))
    else:
        vanishing, per_frame, fallback = _vanishing_point(frames, segments, size, seed)


    # Intercepts on the bottom row of every segment that points at its frame's vanishing point
    # (on a curve that is where the lane near the car points) or, without one, at the overall one.
    xs, weights, frame_of = [], [], []
    for index, (frame_segments, found) in enumerate(zip(segments, per_frame)):
        if not len(frame_segments):
            continue
        point = found[0] if found is not None else vanishing.point
        if abs(point[1] - vanishing.y) > rg.CONSISTENT_ROWS * h:
            point = vanishing.point
        # near the car only: a lens's distortion (uncorrected without a calibration) bends the
        # lines, and the quad's bottom must sit on where they really are
        near_row = vanishing.y + NEAR_BAND * (hood - vanishing.y)
        below = frame_segments[(frame_segments[:, 1] + frame_segments[:, 3]) / 2 > near_row]
        keep = below[rg.pointing_at(below, point, 2 * rg.INLIER_ANGLE_DEG)]
        xs.append(rg.intercepts(keep, point, hood))
        weights.append(np.hypot(keep[:, 2] - keep[:, 0], keep[:, 3] - keep[:, 1]))
        frame_of.append(np.full(len(keep), index))
    boundaries = rg.ego_boundaries(np.concatenate(xs), np.concatenate(weights), np.concatenate(frame_of), w,
                                   vanishing.x, hood)

    top = rg.quad_top_row(vanishing.y, hood, h)
    focal_assumed = camera.is_ideal
    matrix = CameraModel.ideal(size).matrix if focal_assumed else camera.matrix
    src = rg.source_quad(vanishing.point, boundaries, top, rg.lateral_direction_point(matrix, vanishing.point))
    xm_per_px = lane_width_m / (DST_PERSPECTIVE.dst[2][0] - DST_PERSPECTIVE.dst[1][0])
    perspective = DST_PERSPECTIVE.model_copy(update={
        "src": tuple((round(float(x), 2), round(float(y), 2)) for x, y in src),
        "reference_size": size, "xm_per_px": round(xm_per_px, 8), "ym_per_px": None,
        "hood_row": float(hood) if hood < h else None,
    })
    pitch, yaw = rg.pitch_yaw_deg(matrix, vanishing.point)
    ym_per_px, ym_source = _y_scale(frames, camera, perspective, dash_period_m)
    if camera.is_ideal:
        perspective = perspective.model_copy(update={"ym_per_px": round(ym_per_px, 6)})
    # a dashed boundary is missed on some frames without making the geometry less sure
    confidence = (vanishing.consistent / len(frames)) * (sum(boundaries.frames) / (2 * len(frames)))
    best = straightest_frame(per_frame, vanishing.x)
    shown = per_frame[best]
    inliers = shown[1] if shown is not None else np.zeros(len(segments[best]), bool)
    return SetupResult(size, len(frames), vanishing, fallback, pitch, yaw, float(matrix[0, 0]), focal_assumed,
                       hood, boundaries, perspective, ym_source, ym_per_px, round(confidence, 3),
                       best, frames[best], segments[best], inliers)


def straightest_frame(per_frame: list[tuple[np.ndarray, np.ndarray] | None], vanishing_x: float) -> int:
    """The sampled frame the preview shows: of those with at least half the most lane segments,
    the one whose own vanishing point is nearest the video's across (a curve moves it sideways),
    so the preview's check, the lane running straight up, can be made on it."""
    counts = [0 if found is None else int(found[1].sum()) for found in per_frame]
    across = {i: abs(float(found[0][0]) - vanishing_x) for i, found in enumerate(per_frame)
              if found is not None and 2 * counts[i] >= max(counts)}
    return min(across, key=across.__getitem__) if across else int(np.argmax(counts))


def _reason(error: rg.RoadGeometryError) -> str:
    """The reason of a "no consistent vanishing point: <reason>" error."""
    return str(error).split(": ", 1)[-1]


Found = tuple[np.ndarray, np.ndarray] | None  # a frame's vanishing point and its segments' inliers


def _vanishing_point(frames: list[np.ndarray], segments: list[np.ndarray], size: tuple[int, int],
                     seed: int) -> tuple[rg.VanishingPoint, list[Found], str | None]:
    """The frames' vanishing point, each frame's own, and why the Hough detector's lines gave
    it (None: RANSAC over the segments did)."""
    rng = np.random.default_rng(seed)
    per_frame = [rg.frame_vanishing_point(s, rng) for s in segments]
    try:
        return rg.combine_vanishing_points([found[0] for found in per_frame if found is not None], size), per_frame, None
    except rg.RoadGeometryError as own:
        detector = HoughConfig()
        per_frame = [rg.lines_vanishing_point(frame_lines(f, detector), s) for f, s in zip(frames, segments)]
        try:
            vanishing = rg.combine_vanishing_points([found[0] for found in per_frame if found is not None], size)
        except rg.RoadGeometryError as theirs:
            raise rg.RoadGeometryError(f"{own}; with the Hough detector's lines, {_reason(theirs)}"
                                       " (give it with --vanishing-point X,Y: where the lane's lines meet,"
                                       " read off a frame)") from None
        return vanishing, per_frame, f"from the Hough detector's lines: RANSAC over the segments found none ({_reason(own)})"


def _given_vanishing_point(point: tuple[float, float], frames: int,
                           size: tuple[int, int]) -> tuple[list[Found], str]:
    """No frame's own point (the given one serves every frame) and what the output says of it."""
    w, h = size
    if not (0 <= point[0] < w and 0 <= point[1] < h):
        raise rg.RoadGeometryError(f"the vanishing point ({point[0]:g}, {point[1]:g}) is outside the {w}x{h} frame")
    return [None] * frames, "given with --vanishing-point"


def _y_scale(frames: list[np.ndarray], camera: CameraModel, perspective: PerspectiveConfig,
             dash_period_m: float) -> tuple[float, str]:
    """ym_per_px and how it was found (see the module docstring for the order)."""
    if not camera.is_ideal:
        birdseye = build_birdseye(camera, perspective)
        return birdseye.ym_per_px, "derived from the calibration"
    # the canvas does not depend on ym: any value serves for the warp
    birdseye = build_birdseye(camera, perspective.model_copy(update={"ym_per_px": 1.0}))
    canvases = [cv2.cvtColor(birdseye.warp(f), cv2.COLOR_BGR2GRAY) for f in frames]
    columns = (perspective.dst[1][0] * birdseye.work_scale, perspective.dst[2][0] * birdseye.work_scale)
    found = rg.dash_period_px(canvases, columns)
    if found is not None:
        period_work, count = found
        period = period_work / birdseye.work_scale
        return dash_period_m / period, (f"estimated from the dashed line: {dash_period_m:g} m dash + gap over"
                                        f" {period:.0f} canvas px, on {count} frames")
    ideal = CameraModel.ideal(camera.size)
    canvas_from_undistorted = build_birdseye(ideal, perspective.model_copy(update={"ym_per_px": 1.0})).canvas_from_undistorted
    ym = derive_ym_per_px(ideal, canvas_from_undistorted, perspective.xm_per_px)
    return ym, (f"GUESSED from an assumed focal length of {ideal.matrix[0, 0]:.0f} px (no dashed line to"
                " measure; calibrate the camera or measure it)")


def fit_warnings(config: LanetrackConfig, size: tuple[int, int], frames: int, measured: int,
                 video: Path | str) -> list[str]:
    """Why a preset may not fit the video it just ran on, each with the way out: lanes measured
    on fewer than MIN_MEASURED_SHARE of the frames, or a calibration made at another size
    scaled onto it (a sign of another camera)."""
    hint = f"make a preset from this video with: lanetrack setup {video} -o my_camera.toml"
    out = []
    if frames and measured < MIN_MEASURED_SHARE * frames:
        out.append(f"lanes measured on only {measured} of {frames} frames ({100 * measured / frames:.0f}%):"
                   f" the preset {config.name!r} may not fit this camera; {hint}")
    calibration = config.camera.calibration
    if calibration is not None:
        lens = CameraModel.load(calibration)
        calibrated = lens.size
        if lens.size_known and tuple(calibrated) != tuple(size):
            out.append(f"the calibration {calibration.name} is for {calibrated[0]}x{calibrated[1]} frames and was"
                       f" scaled onto this {size[0]}x{size[1]} video: right for a resized copy of the same camera,"
                       f" wrong for another one (calibrate it, or {hint})")
    return out


def _fmt_point(point: tuple[float, float]) -> str:
    return f"[{point[0]:g}, {point[1]:g}]"


def preset_toml(result: SetupResult, name: str, calibration: str | None, lane_width_m: float) -> str:
    """The preset as a commented TOML file (every key `lanetrack config show` lists can be added)."""
    p, vp, b = result.perspective, result.vanishing, result.boundaries
    focal = f"assuming a focal length of {result.focal_px:.0f} px" if result.focal_assumed else "calibrated"
    hood = f"rows {result.hood_top}-{result.size[1] - 1}" if result.hood_top < result.size[1] else "none in view"
    lines = [
        f"# Preset written by `lanetrack setup` for a {result.size[0]}x{result.size[1]} camera; adjust freely.",
        f"# Found on {result.frames} sampled frames (confidence {result.confidence:.2f}):",
        f"#   vanishing point ({vp.x:.1f}, {vp.y:.1f}) px on {vp.consistent} frames, horizon row {vp.y:.0f}",
        *([] if result.vanishing_fallback is None else [f"#   ({result.vanishing_fallback})"]),
        f"#   pitch {result.pitch_deg:.2f} deg (+ down), yaw {result.yaw_deg:.2f} deg (+ right), {focal}",
        f"#   hood: {hood}; lane boundaries at row {b.row:.0f}: x {b.left_x:.1f} and {b.right_x:.1f}",
        f'name = "{name}"',
        "",
        "[camera]",
    ]
    if calibration is None:
        lines.append("# no calibration: the frames are used as they are (lens taken as distortion-free)")
    else:
        lines += [f'calibration = "{calibration}"   # relative to this file',
                  'on_size_mismatch = "scale"']
    lines += [
        "",
        "[perspective]",
        "# src: the ego lane's boundaries (lines through the vanishing point) from the hood up to",
        f"# {rg.QUAD_DEPTH_FRACTION:g} of the way down from the horizon: a rectangle on a flat road.",
        "# dst: where that rectangle lands in the bird's-eye canvas.",
        f"src = [{', '.join(_fmt_point(pt) for pt in p.src)}]",
        f"dst = [{', '.join(_fmt_point(pt) for pt in p.dst)}]",
        f"size = [{p.size[0]}, {p.size[1]}]",
        f"reference_size = [{p.reference_size[0]}, {p.reference_size[1]}]   # the video size the src is for",
        f"work_scale = {p.work_scale:g}",
        f"xm_per_px = {p.xm_per_px:.8g}   # a {lane_width_m:g} m lane over the dst rectangle's width",
    ]
    if p.hood_row is not None:
        lines.append(f"hood_row = {p.hood_row:g}   # the hood or dashboard from here down: nothing drawn on it")
    if p.ym_per_px is None:
        lines.append(f"# ym_per_px unset: {result.ym_source} ({result.ym_per_px:.5f} m/px)")
    else:
        lines.append(f"ym_per_px = {p.ym_per_px:.6g}   # {result.ym_source}")
    return "\n".join(lines) + "\n"


def preview_image(result: SetupResult, birdseye_frame: np.ndarray) -> np.ndarray:
    """The preview: the undistorted frame with its segments (lane-line inliers green), the horizon
    (cyan), the vanishing point, the hood row (magenta) and the quad (yellow), beside
    `birdseye_frame`, the same frame through the new preset, both PREVIEW_HEIGHT tall, and the
    legend of those colours below them."""
    image = result.preview_frame.copy()
    w, h = result.size
    thickness = max(1, round(h / 360))
    for segment, inlier in zip(result.preview_segments.astype(int), result.preview_inliers):
        cv2.line(image, tuple(segment[:2]), tuple(segment[2:]), INLIER_COLOR if inlier else OUTLIER_COLOR,
                 thickness + inlier, cv2.LINE_AA)
    vp = result.vanishing
    cv2.line(image, (0, round(vp.y)), (w - 1, round(vp.y)), HORIZON_COLOR, thickness, cv2.LINE_AA)
    cv2.circle(image, (round(vp.x), round(vp.y)), 4 * thickness, HORIZON_COLOR, thickness, cv2.LINE_AA)
    if result.hood_top < h:
        cv2.line(image, (0, result.hood_top), (w - 1, result.hood_top), HOOD_COLOR, thickness, cv2.LINE_AA)
    quad = np.round(np.array(result.perspective.src)).astype(np.int32)
    cv2.polylines(image, [quad], True, QUAD_COLOR, thickness + 1, cv2.LINE_AA)
    left = cv2.resize(image, (round(w * PREVIEW_HEIGHT / h), PREVIEW_HEIGHT), interpolation=cv2.INTER_AREA)
    bh, bw = birdseye_frame.shape[:2]
    right = cv2.resize(birdseye_frame, (round(bw * PREVIEW_HEIGHT / bh), PREVIEW_HEIGHT))
    pictures = np.hstack([left, right])
    return np.vstack([pictures, legend_strip(pictures.shape[1])])


def legend_strip(width: int) -> np.ndarray:
    """The preview's legend, `width` wide: a swatch and the meaning of each colour, wrapped into
    as many lines as it needs, light on dark grey."""
    margin, swatch = 12, 18
    placed, x, line = [], margin, 0
    for color, label in LEGEND:
        (text_w, _), _ = cv2.getTextSize(label, LEGEND_FONT, LEGEND_SCALE, 1)
        item_w = text_w + (swatch + 6 if color is not None else 0)
        if x > margin and x + item_w > width - margin:
            x, line = margin, line + 1
        placed.append((x, line, color, label))
        x += item_w + 2 * margin
    strip = np.full(((line + 1) * LEGEND_LINE_PX + margin, width, 3), 40, np.uint8)
    for x, line, color, label in placed:
        base = margin // 2 + (line + 1) * LEGEND_LINE_PX - 7
        if color is not None:
            cv2.rectangle(strip, (x, base - swatch + 4), (x + swatch, base + 4), color, cv2.FILLED)
            x += swatch + 6
        cv2.putText(strip, label, (x, base), LEGEND_FONT, LEGEND_SCALE, (235, 235, 235), 1, cv2.LINE_AA)
    return strip


def describe(result: SetupResult) -> list[str]:
    """What was found, one finding a line (what `lanetrack setup` prints)."""
    vp, b = result.vanishing, result.boundaries
    h = result.size[1]
    focal = (f"assuming a focal length of {result.focal_px:.0f} px" if result.focal_assumed
             else f"calibrated focal length {result.focal_px:.0f} px")
    pitch = f"{abs(result.pitch_deg):.2f} deg {'down' if result.pitch_deg >= 0 else 'up'}"
    yaw = f"{abs(result.yaw_deg):.2f} deg {'right' if result.yaw_deg >= 0 else 'left'}"
    hood = (f"rows {result.hood_top}-{h - 1} (static across the frames)" if result.hood_top < h
            else "none in view")
    quad = ", ".join(f"({x:.0f}, {y:.0f})" for x, y in result.perspective.src)
    fallback = [] if result.vanishing_fallback is None else [f"                 ({result.vanishing_fallback})"]
    return [
        (f"vanishing point  ({vp.x:.1f}, {vp.y:.1f}) px, on {vp.consistent} of {result.frames} sampled frames"
         f" (spread {vp.spread_px[0]:.1f} px across, {vp.spread_px[1]:.1f} px up/down)"),
        *fallback,
        f"horizon          row {vp.y:.0f} of {h}",
        f"camera           pitch {pitch}, yaw {yaw} ({focal}; roll taken as 0)",
        f"hood             {hood}",
        (f"ego lane         x {b.left_x:.0f} and {b.right_x:.0f} at row {b.row:.0f} ({result.lane_width_px:.0f} px),"
         f" seen on {b.frames[0]} and {b.frames[1]} of {result.frames} frames"),
        f"quad (src)       {quad}",
        (f"scales           xm_per_px {result.perspective.xm_per_px:.6f}, ym_per_px {result.ym_per_px:.5f}"
         f" ({result.ym_source})"),
        f"confidence       {result.confidence:.2f}",
    ]

"""Typed, frozen configuration: one pydantic model per pipeline stage, loaded from TOML.

Every model forbids unknown keys, so a typo in a preset fails loudly with the key's dotted
path instead of being silently ignored. Relative paths in a config file resolve against the
file's own folder, so presets work from any working directory. The shipped presets are package
data (`lanetrack.presets`, the repository's configs/ folder) and are named without their suffix:
`load_config("p1")`.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, get_args

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PositiveFloat,
    PositiveInt,
    ValidationError,
    field_validator,
    model_validator,
)

from lanetrack.errors import LanetrackError


def _data_folder(package: str) -> Path:
    """A data package's folder. pip installs packages as plain files, so it is a real path: ffmpeg
    opens the sample, a preset's relative calibration path resolves against it like any file's."""
    return Path(str(resources.files(package)))


CONFIG_DIR = _data_folder("lanetrack.presets")  # the repository's configs/
DEFAULT_PRESET = "udacity"
DEFAULT_CONFIG = CONFIG_DIR / f"{DEFAULT_PRESET}.toml"
SAMPLE_VIDEO = _data_folder("lanetrack.sample") / "sample.mp4"  # the repository's sample_videos/
SAMPLE_TRUTH = SAMPLE_VIDEO.with_name("sample.truth.jsonl")

Byte = Annotated[int, Field(ge=0, le=255)]
Range8 = tuple[int, int]  # inclusive (low, high) on 0..255
Point = tuple[float, float]
MIN_QUAD_AREA_PX = 1.0  # square pixels: a smaller quad has no usable homography
RangeT = TypeVar("RangeT", tuple[int, int], tuple[float, float])
X264Preset = Literal["ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow"]
X264_PRESETS: tuple[str, ...] = get_args(X264Preset)  # fastest (largest file) first


class ConfigError(LanetrackError, ValueError):
    """A config file or override that cannot be used; the message names the key."""


class StageConfig(BaseModel):
    """Base for all stage configs: immutable, no unknown keys."""

    model_config = ConfigDict(frozen=True, extra="forbid")


def _check_range(value: RangeT, upper: float) -> RangeT:
    low, high = value
    if not 0 <= low <= high <= upper:
        raise ValueError(f"expected 0 <= low <= high <= {upper}, got {list(value)}")
    return value


def _quad_area(quad: tuple[Point, Point, Point, Point]) -> float:
    """The signed area of a convex quad (its sign says which way round the corners go); a
    ValueError if it is not one (collinear, repeated or crossing corners), since a homography
    needs four corners in general position."""
    corners = np.array(quad, np.float64)
    following = np.roll(corners, -1, axis=0)
    area = float(np.sum(corners[:, 0] * following[:, 1] - following[:, 0] * corners[:, 1]) / 2)  # shoelace
    edges = following - corners
    after = np.roll(edges, -1, axis=0)
    turns = edges[:, 0] * after[:, 1] - edges[:, 1] * after[:, 0]  # cross product at each corner
    if abs(area) < MIN_QUAD_AREA_PX or not (np.all(turns > 0) or np.all(turns < 0)):
        raise ValueError(f"expected a convex quad, corners in order, got {[list(c) for c in quad]}")
    return area


class CameraConfig(StageConfig):
    """Lens model. Without a calibration file the frames are taken as already undistorted."""

    calibration: Path | None = Field(
        None, description=("`lanetrack calibrate`'s JSON, OpenCV FileStorage YAML/JSON, ROS camera_info YAML"
                           " or K:/D: text; unset: the frames are used as they are")
    )
    on_size_mismatch: Literal["scale", "error"] = Field(
        "scale", description="video size differs from calibration: scale intrinsics or refuse"
    )

    @field_validator("calibration")
    @classmethod
    def _exists(cls, v: Path | None) -> Path | None:
        if v is not None and not v.is_file():
            raise ValueError(f"file not found: {v}")
        return v


class ThresholdConfig(StageConfig):
    """Color and gradient tests that make the binary lane mask (applied in the bird's-eye image)."""

    hls_s: Range8 = Field((120, 255), description="HLS saturation of paint (low, high)")
    hls_s_min_lightness: int = Field(80, ge=0, le=255, description="S test ignores pixels darker than this")
    hls_l: Range8 = Field((205, 255), description="HLS lightness of white paint (low, high)")
    lab_b: Range8 = Field((150, 255), description="LAB b of yellow paint (low, high; 128 is neutral)")
    sobel_kernel: int = Field(3, description="odd Sobel aperture 1..7")
    sobel_x: Range8 = Field((25, 255), description="|d/dx| of lightness, 255 = the kernel's strongest (low, high)")
    magnitude: Range8 = Field((30, 255), description="gradient magnitude, same scale (low, high)")
    direction: tuple[float, float] = Field((0.0, 0.9), description="gradient direction, radians from vertical edges")
    gradient_min_lightness: int = Field(60, ge=0, le=255, description="gradient tests ignore pixels darker than this")
    ridge_width: int = Field(80, ge=3, description="canvas px of road a line must be lighter than")
    ridge_contrast: int = Field(15, ge=0, le=255, description="how much lighter (HLS L levels)")
    ridge_alone_contrast: int | None = Field(
        20, ge=0, le=255, description="a ridge this strong (along the line) counts alone, for worn paint; unset: off"
    )
    max_line_width: int = Field(
        60, ge=3, description="canvas px; paint is narrower: wider yellow regions are blobs, wider pale bands other surfacing")
    daylight_road_lightness: int = Field(
        70, ge=1, le=255, description="HLS L of the bird's-eye image's median by day; in a darker frame the lightness"
        " levels and gradient thresholds above scale down with its median (headlights, dusk)")
    low_light_paint_ratio: float | None = Field(
        3.0, gt=1, description="in a frame darker than by day, a stripe this many times as light as the road beside it"
        " is paint even on a pale band (retroreflective paint under headlights, blurred wide); unset: off")

    @field_validator("hls_s", "hls_l", "lab_b", "sobel_x", "magnitude")
    @classmethod
    def _byte_range(cls, v: tuple[int, int]) -> tuple[int, int]:
        return _check_range(v, 255)

    @field_validator("direction")
    @classmethod
    def _angle_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        return _check_range(v, 3.1416 / 2)

    @field_validator("sobel_kernel")
    @classmethod
    def _odd_kernel(cls, v: int) -> int:
        if v not in (1, 3, 5, 7):
            raise ValueError("must be one of 1, 3, 5, 7")
        return v


class PerspectiveConfig(StageConfig):
    """Road-plane homography: src quad in the undistorted image, dst rectangle in the bird's-eye image.

    The defaults are the Udacity camera's. `ym_per_px` left unset is derived from the calibrated
    camera (see birdseye.derive_ym_per_px).
    """

    src: tuple[Point, Point, Point, Point] = Field(
        ((585, 460), (203.33, 720), (1126.67, 720), (695, 460)),
        description="road quad in the undistorted input at reference_size: top left, bottom left, bottom right,"
                    " top right",
    )
    dst: tuple[Point, Point, Point, Point] = Field(
        ((320, 0), (320, 720), (960, 720), (960, 0)), description="where the src corners go in the canvas"
    )
    size: tuple[PositiveInt, PositiveInt] = Field((1280, 720), description="bird's-eye canvas (w, h) the dst is drawn in")
    reference_size: tuple[PositiveInt, PositiveInt] = Field(
        (1280, 720), description="input size (w, h) the src quad is given for"
    )
    work_scale: float = Field(0.5, gt=0.05, le=1.0, description="mask resolution relative to the canvas")
    xm_per_px: float = Field(3.7 / 640, ge=1e-6, description="meters per canvas px across the road")
    ym_per_px: float | None = Field(
        None, ge=1e-6, description="meters per canvas px along the road; unset: derived from the calibration"
    )
    hood_row: float | None = Field(
        None, gt=0, description="first row of the car's hood or dashboard in the undistorted input at reference_size:"
        " no lane is drawn below it; unset: none in view")

    @field_validator("src", "dst")
    @classmethod
    def _convex(cls, v: tuple[Point, Point, Point, Point]) -> tuple[Point, Point, Point, Point]:
        _quad_area(v)
        return v

    @model_validator(mode="after")
    def _same_orientation(self) -> PerspectiveConfig:
        if (_quad_area(self.src) > 0) != (_quad_area(self.dst) > 0):
            raise ValueError("dst: its corners go round the other way from src's (the view would be mirrored)")
        return self


class SearchConfig(StageConfig):
    """Histogram / sliding-window / look-ahead search; pixel sizes are bird's-eye canvas pixels."""

    histogram_fraction: float = Field(0.5, gt=0, le=1, description="lower part of the mask for the bases")
    base_margin: int = Field(100, ge=0, description="ignore this many px at each side for the bases")
    n_windows: int = Field(9, ge=2, le=50, description="sliding windows stacked over the canvas height")
    margin: int = Field(100, ge=5, description="half width of a sliding window")
    minpix: int = Field(50, ge=1, description="pixels that recenter a window")
    look_ahead_margin: int = Field(80, ge=5, description="half width of the band searched around the prediction")
    min_fit_pixels: int = Field(200, ge=3, description="fewer pixels than this is no fit")
    min_fit_span: int = Field(120, ge=1, description="rows a line must span to fit its own curvature")
    outlier_trigger_px: float = Field(
        12.0, gt=0, description="a fit scattering more (px rms) is refitted on its inliers (a clean line: about 4)")
    outlier_sigmas: float = Field(1.5, gt=0, description="inliers of such a refit are within this many rms of the first fit")
    parallel_tolerance_px: float = Field(
        6.0, gt=0, description="the two lines share one shape unless it leaves a line's pixels this much (px rms) farther"
        " than the line's own fit (the lines do not look parallel: a preset that does not fit the camera, a pitching car)")
    curvature_rate_prior: float = Field(
        0.1, ge=0, description="ridge on a fit's cubic term (curvature changing along the road), in the weighted"
        " normal equations' units (rows scaled to 0..1): solid lines outweigh it 100x, a few worn dashes do not")


Noise = tuple[PositiveFloat, PositiveFloat, PositiveFloat, PositiveFloat]


class TrackingConfig(StageConfig):
    """Per-line Kalman filter and lane-level sanity checks."""

    enabled: bool = Field(True, description="false: the raw per-frame detector (no filter, look-ahead or checks)")
    process_noise: Noise = Field(
        (5e-9, 1e-6, 3e-3, 1.0),
        description="std per frame of (d, a, b, c) of x = d (y-p)^3 + a (y-p)^2 + b (y-p) + c about the canvas's bottom row p",
    )
    rate_noise: Noise = Field((1e-9, 5e-7, 5e-4, 0.45), description="std per frame of the coefficients' rates")
    rate_damping: float = Field(
        0.95, ge=0, le=1, description="rates decay by this per frame (coasting; lower lags a steady drift or curvature ramp more)")
    measurement_noise: Noise = Field(
        (1e-7, 4e-5, 4e-3, 2.5), description="std of a well-supported fit's (d, a, b, c) about the canvas's bottom row"
    )
    max_residual_px: float = Field(20.0, gt=0, description="fits whose pixels scatter more are refused")
    well_supported_pixels: int = Field(3000, ge=1, description="mask area (canvas px) of a confident fit")
    gate_chi2: float = Field(16.3, gt=0, description="Mahalanobis^2 gate (4 dof, 99.7%)")
    lane_width_m: tuple[PositiveFloat, PositiveFloat] = Field((2.8, 4.6), description="plausible lane width (low, high)")
    max_width_change_m: float = Field(
        1.0, gt=0, description="max spread of the width along the lane (about its straight trend, for lines that converge)")
    max_convergence: float = Field(
        0.65, ge=0, description="how much the width may change along a straight trend over the canvas height, share"
        " of the width at the bottom: lines converge under a camera pitched unlike its preset, on a crest, in a dip")
    curvature_ratio: float = Field(4.0, ge=1, description="max ratio of the two lines' curvatures")
    straight_radius_m: float = Field(1500, gt=0, description="lines above this radius skip the ratio test")
    max_lost_frames: int = Field(5, ge=1, description="frames without a good fit before a fresh search")
    hold_frames: int = Field(25, ge=0, description="frames a lost line is held off the good one")
    history: int = Field(8, ge=1, description="fits kept for display")
    min_confidence: float = Field(
        0.5, ge=0, le=1, description="a lane less sure than this is uncertain: drawn as an outline, the HUD says so,"
        " and no departure is warned of (telemetry says why)")
    vehicle_width_m: float = Field(1.8, gt=0, le=4, description="track width: a wheel over a line is a departure")
    departure_time_s: float = Field(
        1.0, ge=0, description="warn of a departure when a wheel would reach a line within this time")
    hold_noise_inflation: float = Field(
        4.0, ge=1, description="a lost line held off the other counts this many times less than a measurement")
    lane_change_position_std_px: float = Field(
        40.0, ge=0, description="after a lane change, how far (std) the new lane's far line may be from one lane width")
    lane_change_hysteresis_m: float = Field(
        0.15, ge=0, description="after a lane change, how far past the vehicle's center the crossed line must go"
        " back before a change back is reported (measurement noise at the crossing is no change and change-back)")
    innovation_smoothing: float = Field(
        0.3, gt=0, le=1, description="weight of the newest innovation in each coefficient's lag average")
    manoeuvre_level: float = Field(
        0.8, gt=0, description="a lag average beyond this (std) raises that coefficient's process noise (by its square)")
    max_process_inflation: float = Field(50.0, ge=1, description="the most a lag raises the process noise variance")

    @field_validator("lane_width_m")
    @classmethod
    def _ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] > v[1]:
            raise ValueError(f"expected low <= high, got {list(v)}")
        return v


class OverlayConfig(StageConfig):
    """Drawing of the lane, the HUD and the mini-map."""

    canvas: Literal["input", "undistorted"] = Field(
        "input", description="draw on the input frame (lane reprojected through the lens) or undistort it"
    )
    lane_color: tuple[Byte, Byte, Byte] = Field((0, 200, 0), description="lane area fill (B, G, R)")
    alpha: float = Field(0.35, ge=0, le=1, description="opacity of the lane fill")
    line_thickness: int = Field(6, ge=1, description="px of the drawn boundaries")
    hud: bool = Field(True, description="draw the numbers (radius, offset, width, confidence; the frames a live"
                                         " source dropped)")
    hud_fps: bool = Field(False, description="also draw the machine's momentary processing FPS (it varies run to"
                                             " run, so the MP4's bytes do too; without it they are the same)")
    hud_refresh_frames: int = Field(5, ge=1, description="the HUD's numbers are redrawn every N frames"
                                    " (status changes show at once)")
    minimap: bool = Field(True, description="draw the bird's-eye mini-map (mask, search windows or band, fits)")
    minimap_width: int = Field(320, ge=64, description="px")


class OutputConfig(StageConfig):
    """Encoder settings of the annotated MP4."""

    directory: Path = Field(Path("out"), description="default folder of outputs (relative to the cwd)")
    codec: str = Field("libx264", description="ffmpeg video encoder")
    preset: X264Preset = Field(
        "veryfast", description="x264 speed against file size; veryfast: the smallest file faster than real time"
    )
    crf: int = Field(23, ge=0, le=51, description="x264 quality: lower is better and larger")


class HoughConfig(StageConfig):
    """The Hough detector (`detector = "hough"`) in the camera image: Canny edges in a trapezoid
    region of interest, probabilistic Hough segments, one straight line a side. Sizes are shares
    of the frame's height or width, so one setting serves any resolution (`lanetrack setup` finds
    its segments with the same edge and segment settings)."""

    canny: tuple[int, int] = Field((60, 150), description="Canny's low and high gradient thresholds")
    roi_top: float = Field(0.5, ge=0, lt=1, description="region of interest: its top row, share of the height")
    roi_top_width: float = Field(0.3, ge=0, le=1, description="width of the region's top edge, share of the"
                                                             " width, centred")
    roi_bottom_width: float = Field(1.0, gt=0, le=1, description="width of its bottom edge (the bottom row)")
    votes: float = Field(0.03, gt=0, le=1, description="accumulator votes a segment needs, share of the height")
    min_length: float = Field(0.035, gt=0, le=1, description="shortest segment, share of the height")
    max_gap: float = Field(0.01, ge=0, le=1, description="longest gap bridged within a segment, share of the height")
    min_angle_deg: float = Field(20.0, ge=0, le=90, description="flatter segments (from horizontal) are not lane lines")
    max_angle_deg: float = Field(85.0, ge=0, le=90, description="steeper segments are not lane lines (poles, edges"
                                                                " of cars)")
    spread: float = Field(0.05, gt=0, le=1, description="a segment whose line crosses the bottom row farther than"
                                                       " this share of the width from its side's median is a stray")
    smoothing: float = Field(0.7, ge=0, lt=1, description="weight of the previous line in the exponential average")
    hold_frames: int = Field(10, ge=0, description="frames a side without segments keeps its last line")

    @field_validator("canny")
    @classmethod
    def _ordered(cls, v: tuple[int, int]) -> tuple[int, int]:
        return _check_range(v, 10_000)

    @model_validator(mode="after")
    def _angles(self) -> HoughConfig:
        if self.min_angle_deg > self.max_angle_deg:
            raise ValueError("min_angle_deg: expected at most max_angle_deg")
        return self


class LanetrackConfig(StageConfig):
    """The whole pipeline's configuration: one section per stage."""

    name: str = Field("custom", description="the preset's name (in benchmark reports)")
    detector: Literal["tracker", "hough"] = Field(
        "tracker", description="tracker: sliding windows, look-ahead and the Kalman tracker; hough: straight"
                               " Hough lines, smoothed (the quick option for a camera without a good preset)")
    camera: CameraConfig = CameraConfig()
    threshold: ThresholdConfig = ThresholdConfig()
    perspective: PerspectiveConfig = PerspectiveConfig()
    search: SearchConfig = SearchConfig()
    tracking: TrackingConfig = TrackingConfig()
    overlay: OverlayConfig = OverlayConfig()
    output: OutputConfig = OutputConfig()
    hough: HoughConfig = HoughConfig()


def _format_validation_error(error: ValidationError, file_label: str, overrides: list[tuple[str, list[str]]]) -> str:
    """One line: what was wrong, named by where it came from: the last override whose key the
    error's key lies in (or contains: a section's own check), otherwise the file."""
    first = error.errors()[0]
    loc = [str(part) for part in first["loc"]]
    key = ".".join(loc) or "(root)"
    message = "unknown key" if first["type"] == "extra_forbidden" else first["msg"].removeprefix("Value error, ")
    source = next((label for label, path in reversed(overrides)
                   if loc[: len(path)] == path or path[: len(loc)] == loc), file_label)
    more = len(error.errors()) - 1
    suffix = f" (and {more} more problem{'s' * (more > 1)})" if more else ""
    return f"{source}: {key}: {message}{suffix}"


def _parse_override(label: str, item: str) -> tuple[list[str], Any]:
    if "=" not in item:
        raise ConfigError(f"{label}: expected section.key=value")
    key, raw = item.split("=", 1)
    path = key.strip().split(".")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
    return path, value


def _apply_override(data: dict[str, Any], label: str, path: list[str], value: Any) -> None:
    node = data
    for part in path[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{label}: {part} is not a section")
        node = child
    node[path[-1]] = value


def _resolve_paths(data: dict[str, Any], base: Path) -> None:
    camera = data.get("camera")
    if isinstance(camera, dict) and isinstance(camera.get("calibration"), str):
        calibration = Path(camera["calibration"])
        if not calibration.is_absolute():
            camera["calibration"] = str((base / calibration).resolve())


def preset_names() -> list[str]:
    """The shipped presets, by the names `load_config` takes."""
    return sorted(path.stem for path in CONFIG_DIR.glob("*.toml"))


def _locate(name_or_path: Path | str) -> tuple[Path, str]:
    """A TOML file, or a shipped preset named without its suffix (`p1`; a file of that name wins),
    and how errors name it."""
    path = Path(name_or_path)
    if path.is_file():
        return path, str(path)
    preset = CONFIG_DIR / f"{path.name}.toml"
    if path.name == str(name_or_path) and not path.suffix and preset.is_file():
        return preset, f"preset {path.name}"
    raise ConfigError(f"config not found: {name_or_path} (a TOML file, or a preset: {', '.join(preset_names())})")


def load_config(path: Path | str | None = None, overrides: Iterable[str] = (),
                flags: Mapping[str, str] | None = None) -> LanetrackConfig:
    """Read a TOML file or a preset by name (default: udacity), apply `section.key=value`
    overrides, validate. `flags` maps a command-line flag as typed (`"--crf 99"`) to the override
    it stands for; a bad value is reported under the flag (`--set ...` for `overrides`), one in the
    file under the file's name."""
    path, file_label = _locate(DEFAULT_PRESET if path is None else path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{file_label}: not valid TOML: {exc}") from None
    _resolve_paths(data, path.resolve().parent)
    applied: list[tuple[str, list[str]]] = []
    for label, item in [*((f"--set {item}", item) for item in overrides), *(flags or {}).items()]:
        key_path, value = _parse_override(label, item)
        _apply_override(data, label, key_path, value)
        _resolve_paths(data, Path.cwd())
        applied.append((label, key_path))
    try:
        return LanetrackConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_validation_error(exc, file_label, applied)) from None


def config_to_toml(config: LanetrackConfig) -> str:
    """Render the effective config as TOML for `lanetrack config show`: sections in stage order,
    each key with its description as a comment, unset keys commented out."""

    def line(model: type[BaseModel], key: str, value: Any) -> str:
        setting = f"# {key} = (unset)" if value is None else f"{key} = {json.dumps(value)}"
        return f"{setting}  # {model.model_fields[key].description}"

    lines = [line(LanetrackConfig, "name", config.name), line(LanetrackConfig, "detector", config.detector)]
    for section, model in config:
        if isinstance(model, BaseModel):
            lines += ["", f"[{section}]  # {(type(model).__doc__ or '').splitlines()[0]}"]
            lines += [line(type(model), key, value) for key, value in model.model_dump(mode="json").items()]
    return "\n".join(lines) + "\n"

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
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator


def _data_folder(package: str) -> Path:
    """A data package's folder. pip installs packages as plain files, so it is a real path: ffmpeg
    opens the sample, a preset's relative calibration path resolves against it like any file's."""
    return Path(str(resources.files(package)))


CONFIG_DIR = _data_folder("lanetrack.presets")  # the repository's configs/
DEFAULT_PRESET = "udacity"
DEFAULT_CONFIG = CONFIG_DIR / f"{DEFAULT_PRESET}.toml"
SAMPLE_VIDEO = _data_folder("lanetrack.sample") / "sample.mp4"  # the repository's sample_videos/
SAMPLE_TRUTH = SAMPLE_VIDEO.with_name("sample.truth.jsonl")

Range8 = Annotated[tuple[int, int], Field(description="inclusive (low, high) on 0..255")]
Point = tuple[float, float]


class ConfigError(ValueError):
    """A config file or override that cannot be used; the message names the key."""


class StageConfig(BaseModel):
    """Base for all stage configs: immutable, no unknown keys."""

    model_config = ConfigDict(frozen=True, extra="forbid")


def _check_range(value: tuple[float, float], upper: float) -> tuple[float, float]:
    low, high = value
    if not 0 <= low <= high <= upper:
        raise ValueError(f"expected 0 <= low <= high <= {upper}, got {list(value)}")
    return value


class CameraConfig(StageConfig):
    """Lens model. Without a calibration file the frames are taken as already undistorted."""

    calibration: Path | None = Field(None, description="JSON written by `lanetrack calibrate`")
    on_size_mismatch: Literal["scale", "error"] = Field(
        "scale", description="video size differs from calibration: scale intrinsics or refuse"
    )


class ThresholdConfig(StageConfig):
    """Color and gradient tests that make the binary lane mask (applied in the bird's-eye image)."""

    hls_s: Range8 = (120, 255)
    hls_s_min_lightness: int = Field(80, ge=0, le=255, description="S test ignores pixels darker than this")
    hls_l: Range8 = (205, 255)
    lab_b: Range8 = (150, 255)
    sobel_kernel: int = Field(3, description="odd Sobel aperture 1..7")
    sobel_x: Range8 = (25, 255)
    magnitude: Range8 = (30, 255)
    direction: tuple[float, float] = Field((0.0, 0.9), description="radians from vertical edges")
    gradient_min_lightness: int = Field(60, ge=0, le=255)
    ridge_width: int = Field(80, ge=3, description="canvas px of road a line must be lighter than")
    ridge_contrast: int = Field(15, ge=0, le=255, description="how much lighter (HLS L levels)")
    ridge_alone_contrast: int | None = Field(
        20, ge=0, le=255, description="a ridge this strong (along the line) counts alone, for worn paint; null: off"
    )
    max_line_width: int = Field(60, ge=3, description="canvas px; wider yellow regions are blobs, not paint")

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

    `ym_per_px` left unset is derived from the calibrated camera (see birdseye.derive_ym_per_px).
    """

    src: tuple[Point, Point, Point, Point] = ((585, 460), (203.33, 720), (1126.67, 720), (695, 460))
    dst: tuple[Point, Point, Point, Point] = ((320, 0), (320, 720), (960, 720), (960, 0))
    size: tuple[int, int] = Field((1280, 720), description="bird's-eye canvas (w, h) the dst is drawn in")
    reference_size: tuple[int, int] = Field((1280, 720), description="input size the src quad is given for")
    work_scale: float = Field(0.5, gt=0.05, le=1.0, description="mask resolution relative to the canvas")
    xm_per_px: float = Field(3.7 / 640, gt=0)
    ym_per_px: float | None = Field(None, gt=0)


class SearchConfig(StageConfig):
    """Histogram / sliding-window / look-ahead search; pixel sizes are bird's-eye canvas pixels."""

    histogram_fraction: float = Field(0.5, gt=0, le=1, description="lower part of the mask for the bases")
    base_margin: int = Field(100, ge=0, description="ignore this many px at each side for the bases")
    n_windows: int = Field(9, ge=2, le=50)
    margin: int = Field(100, ge=5)
    minpix: int = Field(50, ge=1, description="pixels that recenter a window")
    look_ahead_margin: int = Field(80, ge=5)
    min_fit_pixels: int = Field(200, ge=3, description="fewer pixels than this is no fit")
    min_fit_span: int = Field(120, ge=1, description="rows a line must span to fit its own curvature")


class TrackingConfig(StageConfig):
    """Per-line Kalman filter and lane-level sanity checks."""

    enabled: bool = True
    process_noise: tuple[float, float, float] = Field(
        (2e-6, 3e-3, 1.0),
        description="std per frame of (a, b, c) of x = a (y-v)^2 + b (y-v) + c about the vehicle row v",
    )
    rate_noise: tuple[float, float, float] = Field(
        (5e-7, 5e-4, 0.2), description="std per frame of the coefficients' rates"
    )
    rate_damping: float = Field(0.9, ge=0, le=1, description="rates decay by this per frame (coasting)")
    measurement_noise: tuple[float, float, float] = Field(
        (2e-5, 0.02, 3.0), description="std of a well-supported fit's (a, b, c) about the vehicle row"
    )
    max_residual_px: float = Field(20.0, gt=0, description="fits whose pixels scatter more are refused")
    well_supported_pixels: int = Field(3000, ge=1, description="mask area (canvas px) of a confident fit")
    gate_chi2: float = Field(16.3, gt=0, description="Mahalanobis^2 gate (3 dof, 99.9%)")
    lane_width_m: tuple[float, float] = (2.8, 4.6)
    max_width_change_m: float = Field(1.0, gt=0, description="max spread of the width along the lane")
    curvature_ratio: float = Field(4.0, ge=1, description="max ratio of the two lines' curvatures")
    straight_radius_m: float = Field(1500, gt=0, description="lines above this radius skip the ratio test")
    max_lost_frames: int = Field(5, ge=1, description="frames without a good fit before a fresh search")
    hold_frames: int = Field(25, ge=0, description="frames a lost line is held off the good one")
    history: int = Field(8, ge=1, description="fits kept for display")


class OverlayConfig(StageConfig):
    """Drawing of the lane, the HUD and the mini-map."""

    canvas: Literal["input", "undistorted"] = Field(
        "input", description="draw on the input frame (lane reprojected through the lens) or undistort it"
    )
    lane_color: tuple[int, int, int] = (0, 200, 0)
    alpha: float = Field(0.35, ge=0, le=1)
    line_thickness: int = Field(6, ge=1)
    hud: bool = True
    hud_refresh_frames: int = Field(5, ge=1, description="the HUD's numbers are redrawn every N frames"
                                    " (status changes show at once)")
    minimap: bool = True
    minimap_width: int = Field(320, ge=64)


class OutputConfig(StageConfig):
    """Encoder settings of the annotated MP4."""

    directory: Path = Field(Path("out"), description="default folder of outputs (relative to the cwd)")
    codec: str = "libx264"
    preset: Literal[
        "ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow"
    ] = "veryfast"  # the smallest file at faster than real time here (configs/udacity.toml has the figures)
    crf: int = Field(23, ge=0, le=51)


class LanetrackConfig(StageConfig):
    """The whole pipeline's configuration: one section per stage."""

    name: str = "custom"
    camera: CameraConfig = CameraConfig()
    threshold: ThresholdConfig = ThresholdConfig()
    perspective: PerspectiveConfig = PerspectiveConfig()
    search: SearchConfig = SearchConfig()
    tracking: TrackingConfig = TrackingConfig()
    overlay: OverlayConfig = OverlayConfig()
    output: OutputConfig = OutputConfig()

    @model_validator(mode="after")
    def _calibration_exists(self) -> LanetrackConfig:
        path = self.camera.calibration
        if path is not None and not path.is_file():
            raise ValueError(f"camera.calibration: file not found: {path}")
        return self


def _format_validation_error(error: ValidationError, source: str) -> str:
    first = error.errors()[0]
    key = ".".join(str(part) for part in first["loc"]) or "(root)"
    message = first["msg"]
    if first["type"] == "extra_forbidden":
        message = "unknown key"
    more = len(error.errors()) - 1
    suffix = f" (and {more} more problem{'s' * (more > 1)})" if more else ""
    return f"{source}: {key}: {message}{suffix}"


def _parse_override(item: str) -> tuple[list[str], Any]:
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected section.key=value")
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


def _apply_override(data: dict[str, Any], path: list[str], value: Any) -> None:
    node = data
    for part in path[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"--set {'.'.join(path)}: {part} is not a section")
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


def config_path(name_or_path: Path | str) -> Path:
    """A TOML file, or a shipped preset named without its suffix (`p1`); a file of that name wins."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    preset = CONFIG_DIR / f"{path.name}.toml"
    if path.name == str(name_or_path) and not path.suffix and preset.is_file():
        return preset
    raise ConfigError(f"config not found: {name_or_path} (a TOML file, or a preset: {', '.join(preset_names())})")


def load_config(path: Path | str | None = None, overrides: list[str] | None = None) -> LanetrackConfig:
    """Read a TOML file or a preset by name (default: udacity), apply `section.key=value` overrides,
    validate."""
    path = config_path(DEFAULT_PRESET if path is None else path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    _resolve_paths(data, path.resolve().parent)
    for item in overrides or []:
        key_path, value = _parse_override(item)
        _apply_override(data, key_path, value)
        _resolve_paths(data, Path.cwd())
    try:
        return LanetrackConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_validation_error(exc, str(path))) from None


def config_to_toml(config: LanetrackConfig) -> str:
    """Render the effective config as TOML (sections in stage order) for `lanetrack config show`."""
    lines = [f"name = {json.dumps(config.name)}"]
    for section, model in config:
        if not isinstance(model, BaseModel):
            continue
        lines.append(f"\n[{section}]")
        for key, value in model.model_dump(mode="json").items():
            if value is None:
                lines.append(f"# {key} = (unset)")
            else:
                lines.append(f"{key} = {json.dumps(value)}")
    return "\n".join(lines) + "\n"

"""The synthetic road's look: its layout and palette, and the per-pixel painting helpers
(box-filtered coverage, tileable noise) the renderer paints with.

Distances are meters in the road's curvilinear frame (s along the centerline, d to the right of
the lane center); colors are linear 0..1 BGR.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from lanetrack.synth.scenarios import Scene

# Road layout (meters). Line centers of the ego lane are at d = -+lane_width/2.
LINE_WIDTH_M = 0.15
DASH_M, GAP_M = 3.0, 9.0
SHOULDER_M = 0.8
JOINT_SPACING_M = 4.5  # transverse joints of concrete slabs
JOINT_WIDTH_M = 0.02

# Appearance, linear 0..1 BGR.
ASPHALT_GRAY, CONCRETE_GRAY = 0.39, 0.66
JOINT_DARKENING = 0.35
SEAM_WIDTH_M, SEAM_DARKENING = 0.12, 0.45  # a tar-filled pavement seam
SEAM_STRIP_GRAY = 0.14  # a strip of older, paler surfacing right of the seam (an edge on each side)
SEAM_WANDER_PERIOD_M = 160.0  # a seam laid by hand is not parallel to lines painted by machine
CRACK_WIDTH_M, CRACK_DARKENING = 0.05, 0.6  # a narrow crack, or a tar line sealing one
CRACK_WANDER_PERIOD_M = 110.0
OVERPASS_SHADOW_M, OVERPASS_DEPTH = 14.0, 0.7
OVERPASS_SLANT = 0.6  # m along the road per m across: the shadow's edges cross the lines obliquely
GRAVEL_M = 1.0  # gravel strip beyond the paved shoulder
GRASS = np.array([0.20, 0.36, 0.27], np.float32)
GRAVEL = np.array([0.45, 0.47, 0.48], np.float32)
YELLOW = np.array([0.18, 0.72, 0.90], np.float32)
WHITE = np.array([0.90, 0.90, 0.88], np.float32)
HAZE = np.array([0.80, 0.76, 0.72], np.float32)
HOOD = np.array([0.10, 0.10, 0.12], np.float32)
HOOD_SHEEN = np.array([0.22, 0.20, 0.18], np.float32)  # the sky reflected near the hood's edge
HOOD_SHEEN_PX = 12.0  # at 720 rows
HEADLIGHT_HALF_ANGLE_RAD = 0.35  # the beam's light falls to 1/e this far either side of straight ahead
DASHBOARD = np.array([0.03, 0.03, 0.035], np.float32)
DASHBOARD_SIZE = (0.38, 0.22)  # fractions of the image's width and height, in the lower left
ZENITH = np.array([0.78, 0.55, 0.35], np.float32)
TREES = np.array([0.16, 0.26, 0.18], np.float32)
TEXTURE_TILE_PX, TEXTURE_RES_M = 512, 0.02
COARSE_TILE_PX, COARSE_RES_M = 256, 0.25
SHADOW_TILE_PX, SHADOW_RES_M = 1024, 0.08
SHADOW_DEPTH = 0.55  # fraction of light a shadow removes
VEHICLE_SHADOW_DEPTH = 0.6
TREE_ELEVATION_RAD = (0.01, 0.06)
VIGNETTE = 0.25  # brightness lost in the image corners
OPTICS_BLUR_SIGMA_PX = 0.6  # at 1280x720, scaled with the width
GLASS = np.array([0.55, 0.9])  # window band, fractions of the body height
NEAR_PLANE_M = 1.0  # vehicle faces closer than this to the camera plane are not drawn
EDGE_SUBDIVISIONS = 6  # straight box edges bend through the lens
REFERENCE_WIDTH_PX = 1280
NOISE_BANK_HEIGHTS = 3  # noise buffer height in frames
NOISE_OFFSETS = 997  # distinct per-frame windows (prime: no short repeats)


def value_noise(rng: np.random.Generator, shape: tuple[int, int], cells: list[int]) -> np.ndarray:
    """Tileable smooth noise in about -1..1: octaves of upsampled random grids (wrapped)."""
    out = np.zeros(shape, np.float32)
    for i, n in enumerate(cells):
        grid = rng.standard_normal((n, n)).astype(np.float32)
        wrapped = np.pad(grid, ((0, 1), (0, 1)), mode="wrap")
        up = cv2.resize(wrapped, (shape[1] + shape[1] // n, shape[0] + shape[0] // n),
                        interpolation=cv2.INTER_CUBIC)[: shape[0], : shape[1]]
        out += up / (2 ** i)
    return out / max(1e-6, float(np.abs(out).max()))


def coverage(distance_inside: np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """Box-filtered coverage of a region from the signed distance into it (m) and the footprint."""
    return np.clip(distance_inside / footprint + 0.5, 0.0, 1.0)


def wrap(values: np.ndarray, period: float) -> np.ndarray:
    """values mod period (np.mod is ~5x slower on float32)."""
    return values - np.floor(values * np.float32(1 / period)) * np.float32(period)


def surface_marks(pavement: np.ndarray, d: np.ndarray, s_abs: np.ndarray, fp_d: np.ndarray,
                  scene: Scene) -> np.ndarray:
    """The pavement gray with the scene's seam and crack, none of them paint: a tar seam between
    two surfacings (the one right of it `seam_step_gray` lighter, or darker), with a pale strip
    beside it, and a narrow dark crack (or the tar line sealing one)."""
    if scene.seam_m is not None:
        across = d - np.float32(scene.seam_m)  # from the seam
        if scene.seam_wander_m:
            across -= np.float32(scene.seam_wander_m) * np.sin(s_abs * np.float32(2 * np.pi / SEAM_WANDER_PERIOD_M))
        strip = scene.seam_strip_m / 2 + SEAM_WIDTH_M / 4  # from the seam's middle to the strip's
        pavement = (pavement + np.float32(scene.seam_step_gray) * coverage(across, fp_d)
                    + SEAM_STRIP_GRAY * coverage(scene.seam_strip_m / 2 - np.abs(across - np.float32(strip)), fp_d)) \
            * (1 - SEAM_DARKENING * coverage(SEAM_WIDTH_M / 2 - np.abs(across), fp_d))
    if scene.crack_m is not None:
        off_crack = d - np.float32(scene.crack_m) - np.float32(scene.crack_wander_m) * np.sin(
            s_abs * np.float32(2 * np.pi / CRACK_WANDER_PERIOD_M))
        pavement = pavement * (1 - CRACK_DARKENING * coverage(CRACK_WIDTH_M / 2 - np.abs(off_crack), fp_d))
    return pavement


def footprints(values: np.ndarray) -> np.ndarray:
    """|d/dcol| + |d/drow| of a per-pixel quantity (m per pixel), edges replicated."""
    out = np.empty_like(values)
    out[:, :-1] = np.abs(values[:, 1:] - values[:, :-1])
    out[:, -1] = out[:, -2]
    rows = np.abs(values[1:] - values[:-1])
    out[:-1] += rows
    out[-1] += rows[-1]
    return out


def scene_light(scene: Scene, azimuth: np.ndarray, distance: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Each pixel's share of daylight: the ambient light, plus on the road (`visible`, at
    `distance` m, `azimuth` rad right of straight ahead) the headlights' cone, whose light falls
    with the distance and the angle (a car on the road is lit as the road under it)."""
    ambient, reach = scene.ambient_light, scene.headlight_range_m
    if reach is None:
        return np.full(distance.shape, ambient)
    cone = np.exp(-((azimuth / HEADLIGHT_HALF_ANGLE_RAD) ** 2)) / (1 + (distance / reach) ** 2)
    return ambient + (1 - ambient) * np.where(visible, cone, 0.0)

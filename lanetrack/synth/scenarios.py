"""Synthetic scenes: the `Scene` that defines one clip and the named SCENARIOS.

A scene and its seed render the same video every time (`lanetrack.synth.renderer`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

# Curvature profile segments (meters).
LEAD_STRAIGHT_M = (30.0, 70.0)
TRANSITION_M = (30.0, 80.0)
SEGMENT_M = (60.0, 180.0)


class Scene(BaseModel):
    """Everything that defines one clip; a scene and its seed render the same video every time."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    duration_s: float = Field(10.0, gt=0, le=3600)
    fps: float = Field(25.0, gt=0, le=120)
    size: tuple[int, int] = (1280, 720)
    seed: int = Field(0, ge=0)
    speed_mps: float = Field(25.0, gt=0, le=60)
    radius_range_m: tuple[float, float] = Field((250.0, 3000.0), description="arcs' radius range")
    straight_probability: float = Field(0.3, ge=0, le=1, description="chance a segment is straight")
    curvature_scale: float = Field(1.0, ge=0, le=4, description="multiplies every curvature")
    lane_width_m: float = Field(3.7, ge=2.5, le=5.0)
    drift_m: float = Field(0.35, ge=0, le=0.5, description="amplitude of the lateral drift")
    asphalt_texture: float = Field(1.0, ge=0, le=2)
    concrete: float = Field(0.0, ge=0, le=1, description="fraction of the road on concrete patches")
    shadows: float = Field(0.0, ge=0, le=0.8, description="fraction of the road under tree shadows")
    paint_contrast: float = Field(1.0, ge=0.05, le=1, description="1 fresh paint, lower is faded")
    paint_wear: float = Field(0.0, ge=0, le=0.9, description="fraction of paint worn off in blotches")
    vehicles: int = Field(2, ge=0, le=20)
    brightness_variation: float = Field(0.1, ge=0, le=0.5, description="amplitude of exposure drift")
    noise_sigma: float = Field(2.0, ge=0, le=20, description="sensor noise std in 8-bit levels")
    crf: int = Field(20, ge=0, le=51)
    camera_yaw_deg: float | None = Field(
        None, description="camera yaw right of the lane direction; unset: derived from the preset"
    )
    camera_pitch_offset_deg: float = Field(
        0.0, ge=-5, le=5, description="the camera looks this much further down than its preset implies (negative:"
        " up): the preset no longer fits, and the lines converge or diverge in the bird's-eye view")
    transition_m: tuple[float, float] = Field(TRANSITION_M, description="clothoid transitions' length range")
    segment_m: tuple[float, float] = Field(SEGMENT_M, description="arcs' and straights' length range")
    lateral_moves: tuple[tuple[float, float, float], ...] = Field(
        (), description="(start s, duration s, shift m): smooth sideways moves of the vehicle, right"
        " positive, on top of the drift; a shift of one lane width is a lane change")
    seam_m: float | None = Field(
        None, description="lateral position d of a tar seam along the road between two shades of pavement")
    seam_strip_m: float = Field(
        0.0, ge=0, le=1.5, description="width of a pale strip of surfacing right of the seam (0: none)")
    seam_wander_m: float = Field(
        0.0, ge=0, le=1.0, description="amplitude of the seam's sideways wander along the road")
    seam_step_gray: float = Field(
        0.08, ge=-0.2, le=0.2, description="how much lighter the pavement right of the seam is (linear"
        " gray; negative: darker)")
    crack_m: float | None = Field(
        None, description="lateral position d of a narrow crack along the road (none if unset)")
    crack_wander_m: float = Field(
        0.0, ge=0, le=1.0, description="amplitude of the crack's sideways wander along the road")
    overpass_spacing_m: float | None = Field(
        None, gt=0, description="distance between the oblique shadow bands of overpasses (none if unset)")
    ambient_light: float = Field(
        1.0, gt=0, le=1, description="daylight's share of the scene's light (1 day; a few hundredths at night)")
    headlight_range_m: float | None = Field(
        None, gt=0, description="distance at which the headlights' light on the road has fallen to half (none:"
        " no headlights)")
    paint_gain: float = Field(
        1.0, ge=1, le=8, description="paint's lightness over daylight's (retroreflective paint under headlights"
        " shines back several times as bright)")
    blur_scale: float = Field(
        1.0, ge=1, le=10, description="multiplies the lens's blur (a night's wide aperture and long exposure blur more)")
    dashboard: bool = Field(False, description="a dark dashboard over the image's lower left")

    @model_validator(mode="after")
    def _check(self) -> Scene:
        low, high = self.radius_range_m
        if not 0 < low <= high:
            raise ValueError(f"radius_range_m: expected 0 < low <= high, got {list(self.radius_range_m)}")
        for name in ("transition_m", "segment_m"):
            low, high = getattr(self, name)
            if not 0 < low <= high:
                raise ValueError(f"{name}: expected 0 < low <= high, got {[low, high]}")
        if any(duration <= 0 for _, duration, _ in self.lateral_moves):
            raise ValueError("lateral_moves: every duration must be positive")
        if min(self.size) < 64:
            raise ValueError(f"size: at least 64x64, got {list(self.size)}")
        return self

    @property
    def frame_count(self) -> int:
        return max(1, round(self.duration_s * self.fps))


SCENARIOS: dict[str, Scene] = {
    "easy_straight": Scene(seed=1, straight_probability=1.0, vehicles=1, noise_sigma=1.5,
                           brightness_variation=0.05),
    "gentle_curves": Scene(seed=2, radius_range_m=(800, 3000), straight_probability=0.2, vehicles=3),
    "shadows_concrete": Scene(seed=3, radius_range_m=(600, 3000), concrete=0.6, shadows=0.35,
                              brightness_variation=0.2, vehicles=3),
    "worn_paint": Scene(seed=4, radius_range_m=(600, 3000), paint_contrast=0.35, paint_wear=0.4,
                        noise_sigma=3.0, vehicles=2),
    "tight_curves": Scene(seed=5, radius_range_m=(250, 600), straight_probability=0.1, speed_mps=17.0,
                          vehicles=2),
    "mixed": Scene(seed=6, radius_range_m=(400, 3000), straight_probability=0.2, concrete=0.3,
                   shadows=0.2, paint_wear=0.15, brightness_variation=0.15, vehicles=4),
    # Curvature changing fast: short clothoids between tight arcs, so a lagging filter shows.
    "sharp_transitions": Scene(seed=7, radius_range_m=(200, 500), straight_probability=0.15,
                               transition_m=(12.0, 25.0), segment_m=(25.0, 60.0), speed_mps=20.0,
                               vehicles=1),
    # Right into the next lane, then back: the ego lane (and lane_index) changes at each crossing.
    "lane_change": Scene(seed=8, duration_s=11.0, radius_range_m=(800, 3000), straight_probability=0.4,
                         drift_m=0.1, vehicles=0, lateral_moves=((1.0, 4.0, 3.7), (6.0, 4.0, -3.7))),
    # Drifting until a wheel is over a line, right then left, and back each time.
    "drift": Scene(seed=9, duration_s=12.0, radius_range_m=(1000, 3000), straight_probability=0.5,
                   drift_m=0.05, vehicles=1, lateral_moves=((1.0, 2.5, 1.2), (4.0, 2.5, -1.2),
                                                            (6.5, 2.5, -1.2), (9.5, 2.5, 1.2))),
    # A straight road with a tar seam in the lane beside lighter pavement, under overpass shadows;
    # a pale strip of surfacing right of the seam, wandering toward the dashed line and away,
    # looks like paint to the brightness and edge tests and is solid where the line is dashed.
    "seam_overpass": Scene(seed=10, straight_probability=1.0, seam_m=1.0, seam_strip_m=0.45,
                           seam_wander_m=0.2, overpass_spacing_m=90.0, vehicles=2),
    # Not paint, inside the lane: a dark crack (a tar line) wandering up to the dashed line, and a
    # seam near the yellow line with darker pavement right of it.
    "dark_crack": Scene(seed=11, radius_range_m=(1500, 3000), straight_probability=0.5, seam_m=-1.3,
                        seam_step_gray=-0.08, crack_m=1.45, crack_wander_m=0.3, vehicles=1),
    # A seam with lighter pavement right of it hugging the dashed line from inside the lane (as on
    # a freeway whose lanes were paved apart), and a tar line wandering across the lane.
    "seam_crack": Scene(seed=12, radius_range_m=(1000, 3000), straight_probability=0.3, seam_m=1.6,
                        seam_wander_m=0.1, crack_m=-0.2, crack_wander_m=0.8, vehicles=2),
    # The preset's camera pitched 1 deg up from where the preset has it (mounted otherwise, or a
    # road rising ahead): straight lines converge in the bird's-eye view, by over 1 m across it.
    "pitched_camera": Scene(seed=13, straight_probability=1.0, camera_pitch_offset_deg=-1.0, crack_m=1.6,
                            crack_wander_m=0.25, vehicles=1),
    # Night: black sky, the road lit only by the headlights' cone, fading with distance, the
    # retroreflective paint shining back, a blurrier lens, and a dark dashboard over the lower
    # left of the image, hiding the left line near the car.
    "night": Scene(seed=14, radius_range_m=(800, 3000), straight_probability=0.3, ambient_light=0.03,
                   headlight_range_m=22.0, paint_gain=3.0, blur_scale=3.0, dashboard=True,
                   brightness_variation=0.05, noise_sigma=3.0, vehicles=1),
}
SAMPLE_SCENARIO = "mixed"
LANE_CHANGE_VARIANTS = "lane_change_varied"
CHANGE_DURATION_S = (2.0, 8.0)


def lane_change_variant(seed: int) -> Scene:
    """A lane-change scene drawn from `seed`: one or two changes (the second back to the first
    lane, the road has one lane either side) over 2-8 s each, either direction, starting at
    different times, on lanes 3.0-3.9 m wide at 15-33 m/s, on straights and curves down to 300-1500 m radius,
    with a drift of up to 0.35 m and up to 3 other vehicles."""
    rng = np.random.default_rng([seed, 27])
    width_m = float(rng.uniform(3.0, 3.9))
    direction = 1.0 if rng.random() < 0.5 else -1.0
    start_s, moves = float(rng.uniform(0.5, 2.5)), []
    for _ in range(1 if rng.random() < 0.35 else 2):
        duration_s = float(rng.uniform(*CHANGE_DURATION_S))
        moves.append((round(start_s, 2), round(duration_s, 2), direction * width_m))
        start_s += duration_s + float(rng.uniform(0.0, 2.0))
        direction = -direction
    end_s = moves[-1][0] + moves[-1][1] + 1.5
    return Scene(seed=seed, duration_s=round(end_s, 2), lane_width_m=width_m, speed_mps=float(rng.uniform(15, 33)),
                 radius_range_m=(float(rng.uniform(300, 1500)), 3000.0), straight_probability=0.3,
                 drift_m=float(rng.uniform(0.0, 0.35)), vehicles=int(rng.integers(0, 4)), lateral_moves=tuple(moves))


def scenario(name: str, **overrides: Any) -> Scene:
    """A named scene (fixed seed) with some fields replaced, validated like the scene itself
    (pydantic's ValidationError names the bad field); KeyError lists the names. LANE_CHANGE_VARIANTS
    is a family: its `seed` override picks the variant (`lane_change_variant`)."""
    if name == LANE_CHANGE_VARIANTS:
        base = lane_change_variant(int(overrides.get("seed", 0)))
    elif name not in SCENARIOS:
        raise KeyError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS)}, {LANE_CHANGE_VARIANTS}")
    else:
        base = SCENARIOS[name]
    return Scene.model_validate({**base.model_dump(), **overrides}) if overrides else base

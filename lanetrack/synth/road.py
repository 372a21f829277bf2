"""The synthetic road: a centerline integrated from a random curvature profile, and the
vehicles on it.

Heading is measured from +y toward +x, so a positive curvature bends right; a vehicle's d is its
lateral offset, positive to the right of the lane center.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from lanetrack.synth.scenarios import LEAD_STRAIGHT_M, Scene

# Sampling of the world.
TABLE_STEP_M = 0.05  # centerline table resolution
BEHIND_M = 8.0  # centerline kept behind the vehicle (the bottom row sees ~4.5 m ahead)


@dataclass(frozen=True)
class Road:
    """Centerline sampled every TABLE_STEP_M from s[0]: world x (east), y (north), heading, curvature.

    Heading is measured from +y toward +x, so a positive curvature (dheading/ds) bends right.
    """

    s0: float
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray

    @cached_property
    def grid(self) -> np.ndarray:
        """Arc length of each sample, built once (`at` runs several times a frame)."""
        return self.s0 + TABLE_STEP_M * np.arange(len(self.x))

    def at(self, s: float) -> tuple[float, float, float, float]:
        """(x, y, heading, curvature) at arc length s."""
        x, y, heading, curvature = (float(np.interp(s, self.grid, a))
                                    for a in (self.x, self.y, self.heading, self.curvature))
        return x, y, heading, curvature


def curvature_knots(scene: Scene, length_m: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-linear curvature: a lead straight, then arcs/straights joined by clothoids."""
    s = rng.uniform(*LEAD_STRAIGHT_M)
    knots_s, knots_k = [-BEHIND_M, s], [0.0, 0.0]
    log_r = np.log(scene.radius_range_m)
    while s < length_m:
        if rng.random() < scene.straight_probability:
            target = 0.0
        else:
            target = float(rng.choice((-1.0, 1.0)) / np.exp(rng.uniform(*log_r))) * scene.curvature_scale
        s += rng.uniform(*scene.transition_m)
        knots_s.append(s)
        knots_k.append(target)
        s += rng.uniform(*scene.segment_m)
        knots_s.append(s)
        knots_k.append(target)
    return np.array(knots_s), np.array(knots_k)


def build_road(knots_s: np.ndarray, knots_k: np.ndarray) -> Road:
    """Integrate the curvature profile into a centerline table (trapezoid rule)."""
    s = np.arange(knots_s[0], knots_s[-1], TABLE_STEP_M)
    curvature = np.interp(s, knots_s, knots_k)
    heading = np.concatenate([[0.0], np.cumsum((curvature[1:] + curvature[:-1]) / 2 * TABLE_STEP_M)])

    def integrate(v: np.ndarray) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * TABLE_STEP_M)])

    return Road(float(s[0]), integrate(np.sin(heading)), integrate(np.cos(heading)), heading, curvature)


@dataclass(frozen=True)
class Vehicle:
    """A box in another lane: world arc position s0 at t=0, speed along s, lateral center d."""

    s0: float
    speed_mps: float
    d: float
    length_m: float
    width_m: float
    height_m: float
    color: tuple[float, float, float]

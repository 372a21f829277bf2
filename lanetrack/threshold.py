"""Binary lane mask from color and gradient tests, computed on the bird's-eye image.

Lane paint is bright (HLS lightness), saturated (HLS saturation, for yellow and clean white) or
yellow (LAB b), and its edges are strong, near-vertical gradients once the road is seen from
above. Working on the bird's-eye image means lines are near vertical everywhere, so a single
direction window fits the whole image and only the pixels the search uses are processed.
All tests run on uint8/int16/float32 arrays; nothing here allocates float64 images.
"""

from __future__ import annotations

import cv2
import numpy as np

from lanetrack.config import ThresholdConfig

MASK_ON = 255


def _in_range(channel: np.ndarray, bounds: tuple[int, int]) -> np.ndarray:
    return cv2.inRange(channel, int(bounds[0]), int(bounds[1]))


def color_mask(bgr: np.ndarray, cfg: ThresholdConfig) -> tuple[np.ndarray, np.ndarray]:
    """Pixels passing the color tests (uint8 0/255), plus the HLS lightness the gradient uses."""
    hls = cv2.cvtColor(bgr, cv2.COLOR_BGR2HLS)
    lightness, saturation = hls[..., 1], hls[..., 2]
    bright = _in_range(lightness, cfg.hls_l)
    saturated = _in_range(saturation, cfg.hls_s) & _in_range(lightness, (cfg.hls_s_min_lightness, 255))
    yellow = _in_range(cv2.cvtColor(bgr, cv2.COLOR_BGR2LAB)[..., 2], cfg.lab_b)
    return bright | saturated | yellow, lightness


def gradient_mask(lightness: np.ndarray, cfg: ThresholdConfig) -> np.ndarray:
    """Pixels with a strong, near-vertical edge (uint8 0/255) on the lightness channel.

    Gradients are scaled so that 255 is the largest possible response of the kernel, which
    keeps thresholds independent of the kernel size and of the frame's contrast.
    """
    k = cfg.sobel_kernel
    kx, ky = cv2.getDerivKernels(1, 0, k)
    full_scale = 255.0 * float(np.abs(kx).sum() / 2 * np.abs(ky).sum())
    gx = cv2.Sobel(lightness, cv2.CV_32F, 1, 0, ksize=k, scale=255.0 / full_scale)
    gy = cv2.Sobel(lightness, cv2.CV_32F, 0, 1, ksize=k, scale=255.0 / full_scale)
    ax, ay = np.abs(gx), np.abs(gy)
    sobel_x = (ax >= cfg.sobel_x[0]) & (ax <= cfg.sobel_x[1])
    magnitude = cv2.magnitude(gx, gy)
    strong = (magnitude >= cfg.magnitude[0]) & (magnitude <= cfg.magnitude[1])
    low, high = np.tan(cfg.direction[0]), np.tan(min(cfg.direction[1], np.pi / 2 - 1e-6))
    direction = (ay >= low * ax) & (ay <= high * ax)
    lit = lightness >= cfg.gradient_min_lightness
    return ((sobel_x | strong) & direction & lit).view(np.uint8) * np.uint8(MASK_ON)


def lane_mask(bgr: np.ndarray, cfg: ThresholdConfig) -> np.ndarray:
    """The combined mask (uint8, 0 or 255): color test OR gradient test. `bgr` is not modified."""
    if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        raise ValueError(f"expected a BGR uint8 image, got shape {bgr.shape} dtype {bgr.dtype}")
    color, lightness = color_mask(bgr, cfg)
    return color | gradient_mask(lightness, cfg)

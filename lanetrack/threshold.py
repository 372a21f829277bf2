"""Binary lane mask from color and gradient tests, computed on the bird's-eye image.

Lane paint is yellow (LAB b), bright (HLS lightness) or saturated (HLS saturation), and its
edges are strong, near-vertical gradients once the road is seen from above. The brightness,
saturation and gradient tests also fire on pale concrete, tar seams and shadow edges, so they
only count where the pixel is a ridge: lighter than the road beside it by `ridge_contrast`
(paint is a bright stripe narrower than `ridge_width`; a seam is dark, an edge is one-sided).
Working on the bird's-eye image means lines are near vertical everywhere, so one direction
window fits the whole image and only the pixels the search uses are processed. All tests run
on uint8/float32 arrays; nothing here allocates float64 images.
"""

from __future__ import annotations

import cv2
import numpy as np

from lanetrack.config import ThresholdConfig

MASK_ON = 255


def _in_range(channel: np.ndarray, bounds: tuple[int, int]) -> np.ndarray:
    return cv2.inRange(channel, int(bounds[0]), int(bounds[1]))


def yellow_mask(bgr: np.ndarray, cfg: ThresholdConfig) -> np.ndarray:
    """Yellow paint by LAB b; it stays yellow on pale concrete, where its lightness does not stand out."""
    return _in_range(cv2.cvtColor(bgr, cv2.COLOR_BGR2LAB)[..., 2], cfg.lab_b)


def bright_mask(hls: np.ndarray, cfg: ThresholdConfig) -> np.ndarray:
    """Bright (HLS L) or saturated-and-not-dark (HLS S) pixels."""
    lightness, saturation = hls[..., 1], hls[..., 2]
    saturated = _in_range(saturation, cfg.hls_s) & _in_range(lightness, (cfg.hls_s_min_lightness, 255))
    return _in_range(lightness, cfg.hls_l) | saturated


def ridge_mask(lightness: np.ndarray, cfg: ThresholdConfig, scale: float) -> np.ndarray:
    """Pixels lighter than the horizontal mean around them by `ridge_contrast`."""
    width = max(3, round(cfg.ridge_width * scale) | 1)
    surround = cv2.blur(lightness, (width, 1))
    return cv2.compare(cv2.subtract(lightness, surround), cfg.ridge_contrast, cv2.CMP_GE)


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


def lane_mask(bgr: np.ndarray, cfg: ThresholdConfig, *, scale: float = 1.0) -> np.ndarray:
    """The combined mask (uint8, 0 or 255): yellow OR ((bright OR gradient) AND ridge).

    `scale` is the image's size relative to the bird's-eye canvas, in which `ridge_width` is
    given. `bgr` is not modified.
    """
    if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        raise ValueError(f"expected a BGR uint8 image, got shape {bgr.shape} dtype {bgr.dtype}")
    hls = cv2.cvtColor(bgr, cv2.COLOR_BGR2HLS)
    lightness = hls[..., 1]
    candidates = bright_mask(hls, cfg) | gradient_mask(lightness, cfg)
    return yellow_mask(bgr, cfg) | (candidates & ridge_mask(lightness, cfg, scale))

"""The reports' plots as static SVG text, drawn with matplotlib's object-oriented API (no pyplot,
so no global figure state and no GUI backend).

matplotlib is a well-kept library that is already installed with filterpy; SVG keeps the plots
sharp at any zoom and small for line plots. Text stays text (`svg.fonttype = none`), the SVG
carries no date and its ids come from a fixed salt, so the same telemetry gives the same bytes.
Series longer than MAX_POINTS are drawn as their per-bucket minimum and maximum (the envelope a
pixel column would show), so an hour of video costs no more than a minute; colour bands with
many runs are rasterized inside the SVG.
"""

from __future__ import annotations

import io
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType

MAX_POINTS = 2000  # per series: more than a plot's width in pixels
MAX_VECTOR_RUNS = 600  # colour runs drawn as SVG rectangles; more are rasterized
SOURCE_COLOURS = {"measured": "#2e9e44", "predicted": "#f0a020", "none": "#c8c8c8"}
DEPARTURE_COLOUR = "#e0403a"
LANE_CHANGE_COLOUR = "#3060d0"
PLOT_STYLE: dict[RcKeyType, Any] = {"svg.fonttype": "none", "svg.hashsalt": "lanetrack", "font.size": 9, "axes.grid": True,
              "grid.alpha": 0.3, "axes.spines.top": False, "axes.spines.right": False}


@dataclass(frozen=True)
class Series:
    """One plotted quantity: values per frame (NaN where unknown) and its axis label."""

    label: str
    values: np.ndarray
    limits: tuple[float, float] | None = None


@dataclass(frozen=True)
class Run:
    """Frames `start` to `stop` (exclusive) that share one label."""

    start: int
    stop: int
    label: str


def runs(labels: Sequence[str | None]) -> list[Run]:
    """The runs of equal consecutive labels, leaving out those labelled None."""
    found: list[Run] = []
    start = 0
    for index in range(1, len(labels) + 1):
        if index == len(labels) or labels[index] != labels[start]:
            if labels[start] is not None:
                found.append(Run(start, index, str(labels[start])))
            start = index
    return found


def envelope(times_s: np.ndarray, values: np.ndarray, max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """The series itself when short; else per bucket its minimum then its maximum (gaps stay NaN)."""
    if len(values) <= max_points:
        return times_s, values
    size = int(np.ceil(2 * len(values) / max_points))
    count = len(values) // size * size
    buckets = values[:count].reshape(-1, size)
    with warnings.catch_warnings():  # a bucket with no value at all stays a gap
        warnings.simplefilter("ignore", RuntimeWarning)
        low, high = np.nanmin(buckets, axis=1), np.nanmax(buckets, axis=1)
    starts = times_s[:count:size]
    return np.repeat(starts, 2), np.column_stack([low, high]).ravel()


def _svg(figure: Figure) -> str:
    buffer = io.StringIO()
    figure.savefig(buffer, format="svg", metadata={"Date": None})
    text = buffer.getvalue()
    return text[text.index("<svg"):]  # inline in HTML: no XML declaration or DOCTYPE


def _spans(ax, times_s: np.ndarray, step_s: float, found: list[Run], colours: dict[str, str], row: tuple[float, float]) -> None:
    for label, colour in colours.items():
        bars = [(times_s[run.start], times_s[run.stop - 1] - times_s[run.start] + step_s) for run in found
                if run.label == label]
        if bars:
            ax.broken_barh(bars, row, facecolors=colour, linewidth=0, rasterized=len(found) > MAX_VECTOR_RUNS,
                           label=label)


def timeline_svg(times_s: np.ndarray, series: Sequence[Series], sources: Sequence[str],
                 departures: Sequence[str | None], lane_changes_s: Sequence[float]) -> str:
    """One figure over time: a band of where the lane was measured, predicted or not known and
    where a departure warning was on, then one panel per series, departures shaded and lane
    changes marked on every panel."""
    step_s = float(np.median(np.diff(times_s))) if len(times_s) > 1 else 1.0
    warned = runs([None if side is None else f"departure {side}" for side in departures])
    with matplotlib.rc_context(PLOT_STYLE):
        figure = Figure(figsize=(10, 1.1 + 1.45 * len(series)), layout="constrained")
        axes = figure.subplots(len(series) + 1, 1, sharex=True,
                               gridspec_kw={"height_ratios": [0.55] + [1.0] * len(series)})
        band = axes[0]
        _spans(band, times_s, step_s, runs(sources), SOURCE_COLOURS, (1.1, 0.8))
        _spans(band, times_s, step_s, warned, {"departure left": DEPARTURE_COLOUR, "departure right": "#a02020"}, (0.1, 0.8))
        band.set_yticks([0.5, 1.5], ["departure", "lane"])
        band.set_ylim(0, 2)
        band.grid(False)
        if lane_changes_s:
            band.plot([], [], color=LANE_CHANGE_COLOUR, linestyle="--", label="lane change")
        band.legend(loc="upper left", bbox_to_anchor=(1.0, 1.2), fontsize=8, frameon=False)
        for ax, item in zip(axes[1:], series, strict=True):
            t, v = envelope(times_s, item.values)
            ax.plot(t, v, linewidth=0.9, color="#333333")
            ax.set_ylabel(item.label)
            if item.limits is not None:
                ax.set_ylim(*item.limits)
        for ax in axes[1:]:
            for run in warned:
                ax.axvspan(times_s[run.start], times_s[run.stop - 1] + step_s, color=DEPARTURE_COLOUR, alpha=0.15,
                           linewidth=0)
        for ax in axes:
            for time_s in lane_changes_s:
                ax.axvline(time_s, color=LANE_CHANGE_COLOUR, linestyle="--", linewidth=1.0)
        axes[-1].set_xlabel("time (s)")
        axes[-1].set_xlim(times_s[0], times_s[-1] + step_s)
        return _svg(figure)


def histograms_svg(panels: Sequence[tuple[str, Sequence[float | None]]]) -> str:
    """Side-by-side histograms, one per (label, values across videos); a panel without values
    says so."""
    with matplotlib.rc_context(PLOT_STYLE):
        figure = Figure(figsize=(2.6 * len(panels), 2.4), layout="constrained")
        for ax, (label, values) in zip(figure.subplots(1, len(panels), squeeze=False)[0], panels, strict=True):
            data = np.asarray([value for value in values if value is not None and np.isfinite(value)], float)
            if len(data):
                ax.hist(data, bins=min(20, max(5, round(np.sqrt(len(data))))), color="#4a78b0", edgecolor="white", linewidth=0.5)
            else:
                ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)
            ax.set_xlabel(label)
            ax.set_ylabel("videos")
        return _svg(figure)

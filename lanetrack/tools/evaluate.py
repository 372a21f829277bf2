"""Scoring telemetry against ground truth (both in the telemetry JSONL format).

Frames are matched by `frame`, boundary points by row value (no interpolation: a row the
telemetry does not list counts as missing). The near field is the bottom NEAR_FIELD_ROWS rows of
the image, whose height is taken from the truth (it lists every row down to the bottom one).
TuSimple-style accuracy uses the truth rows every `row_step` px from its first row, the rows the
tracker reports.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from lanetrack.geometry.birdseye import TELEMETRY_ROW_STEP
from lanetrack.geometry.measure import MAX_RADIUS_M
from lanetrack.outputs.tusimple import LANES, lane_points
from lanetrack.text import counted

NEAR_FIELD_ROWS = 120
TUSIMPLE_PIXEL_THRESHOLD = 20.0
TUSIMPLE_MATCH_FRACTION = 0.85
RADIUS_EVAL_MAX_M = 3000.0
SIGN_EVAL_MAX_M = 1500.0
CHANGE_WINDOW_FRAMES = 5
SETTLE_PX = 4.0
SETTLE_RUN_FRAMES = 5  # frames in a row within SETTLE_PX that count as settled
WARNING_HORIZON_S = 2.0
MAX_LAG_FRAMES = 40  # a quadratic fit sees curves coming: its curvature can lead by a second
DEFAULT_VEHICLE_WIDTH_M = 1.8
CONFIDENCE_BINS = 10

# Acceptance targets of the tracker on synthetic clips.
TARGETS = {
    "detection_rate": (">=", 0.99),
    "near_x_error_median_px": ("<", 4.0),
    "tusimple_accuracy": (">", 0.95),
    "offset_error_median_m": ("<", 0.10),
    "radius_rel_error_median": ("<", 0.25),
}


@dataclass(frozen=True)
class Stat:
    """Median and 95th percentile of an absolute error; None when there was nothing to compare."""

    median: float | None
    p95: float | None
    count: int

    @classmethod
    def of(cls, errors: Iterable[float]) -> Stat:
        values = np.abs(np.fromiter(errors, dtype=np.float64))
        if len(values) == 0:
            return cls(None, None, 0)
        return cls(float(np.median(values)), float(np.percentile(values, 95)), len(values))


@dataclass(frozen=True)
class LaneScore:
    """TuSimple-style per-lane outcome: false positive / negative rates over frames."""

    false_positive_rate: float | None
    false_negative_rate: float | None


@dataclass(frozen=True)
class LaneChangeScore:
    """Lane changes of the truth (where its `lane_index` changes) against the tracker's `lane
    change left/right` events: `reported` within CHANGE_WINDOW_FRAMES of the crossing in the
    same direction (each truth change matched once), `delays_frames` of those (event minus
    crossing), `spurious` events matching none, and per truth change the frames until both
    boundaries stay within SETTLE_PX of the truth (None: not within the clip)."""

    truth: int
    reported: int
    delays_frames: list[int]
    spurious: int
    settle_frames: list[int | None]


@dataclass(frozen=True)
class DepartureScore:
    """Departure warnings against the truth's wheel-over-line onsets (from its offset and lane
    width and the vehicle width; onsets that a lane change causes are not counted): per onset,
    how long before it the tracker's warning for that side started and held (`leads_s`, None when
    no warning by then), and warnings started with no such onset within WARNING_HORIZON_S."""

    onsets: int
    leads_s: list[float | None]
    false_warnings: int


@dataclass(frozen=True)
class ConfidenceBin:
    """Frames whose confidence is in [low, high) and the share of them whose lane is right
    (every boundary of the truth matched within the TuSimple tolerance): a calibrated confidence
    has `share_right` within its bin."""

    low: float
    high: float
    frames: int
    share_right: float


def reliability(judged: list[tuple[float, bool]]) -> list[ConfidenceBin]:
    """The reliability table: (confidence, right) pairs in CONFIDENCE_BINS bins."""
    out = []
    for index in range(CONFIDENCE_BINS):
        low, high = index / CONFIDENCE_BINS, (index + 1) / CONFIDENCE_BINS
        inside = [right for conf, right in judged if low <= conf < high or (high == 1.0 and conf == 1.0)]
        if inside:
            out.append(ConfidenceBin(low, high, len(inside), float(np.mean(inside))))
    return out


@dataclass(frozen=True)
class EvalReport:
    frames: int
    detection_rate: float
    x_error_px: dict[str, dict[str, Stat]]  # boundary -> field ("near", "far") -> Stat
    tusimple_accuracy: float | None
    tusimple_lanes: dict[str, LaneScore]
    curvature_error_1pm: Stat
    radius_rel_error: Stat
    curvature_sign_agreement: float | None
    offset_error_m: Stat
    lane_width_error_m: Stat
    offset_jitter_m: float | None
    curvature_lag_frames: float | None = None
    lane_changes: LaneChangeScore | None = None
    departures: DepartureScore | None = None
    confidence: list[ConfidenceBin] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def summary(self) -> dict[str, float | None]:
        """The headline numbers the targets are stated in."""
        near = [s.median for s in (self.x_error_px[b]["near"] for b in LANES) if s.median is not None]
        return {
            "detection_rate": self.detection_rate,
            "near_x_error_median_px": max(near) if near else None,
            "tusimple_accuracy": self.tusimple_accuracy,
            "offset_error_median_m": self.offset_error_m.median,
            "radius_rel_error_median": self.radius_rel_error.median,
        }

    def failures(self) -> list[str]:
        """Targets not met (a metric without data, e.g. radius on a straight road, is skipped)."""
        out = []
        for key, value in self.summary().items():
            op, limit = TARGETS[key]
            if value is None:
                continue
            ok = {">=": value >= limit, ">": value > limit, "<": value < limit}[op]
            if not ok:
                out.append(f"{key} = {value:.4g} (target {op} {limit:g})")
        return out


def _by_frame(records: Iterable[dict[str, Any]]) -> dict[int, dict[str, Any]]:
    return {int(r["frame"]): r for r in records}


def _value(record: dict[str, Any] | None, key: str) -> float | None:
    if record is None or not record.get("detected"):
        return None
    value = record.get(key)
    return None if value is None else float(value)


def _pairs(truth: dict[int, dict], estimate: dict[int, dict], key: str) -> list[tuple[float, float]]:
    out = []
    for frame, t in truth.items():
        est, true = _value(estimate.get(frame), key), t.get(key)
        if est is not None and true is not None:
            out.append((est, float(true)))
    return out


def frame_mismatch(truth_records: list[dict[str, Any]], telemetry_records: list[dict[str, Any]]) -> str | None:
    """What differs between the frames of the truth and of the telemetry, or None when they list
    the same frames (scores over different videos, or a part of one, mean nothing unsaid)."""
    truth, estimate = _by_frame(truth_records).keys(), _by_frame(telemetry_records).keys()
    if truth == estimate:
        return None
    return (f"the truth has {len(truth)} frames and the telemetry {len(estimate)}, {len(truth & estimate)} of them"
            " in common")


def common_frames(records: list[dict[str, Any]], others: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The records of `records` whose frame `others` also has."""
    frames = _by_frame(others).keys()
    return [record for record in records if record.get("frame") in frames]


def _boundary_error_px(truth: dict[str, Any], estimate: dict[str, Any] | None) -> float:
    """The larger of the two boundaries' median |x error| on one frame (inf if not reported)."""
    if estimate is None or not estimate.get("detected"):
        return math.inf
    worst = 0.0
    for lane in LANES:
        true_pts, est_pts = lane_points(truth, lane), lane_points(estimate, lane)
        common = true_pts.keys() & est_pts.keys()
        if true_pts and not common:
            return math.inf
        if common:
            worst = max(worst, float(np.median([abs(est_pts[r] - true_pts[r]) for r in common])))
    return worst


def score_lane_changes(truth: dict[int, dict], estimate: dict[int, dict]) -> LaneChangeScore | None:
    """See LaneChangeScore; None when the truth has no `lane_index`."""
    frames = sorted(truth)
    if not frames or truth[frames[0]].get("lane_index") is None:
        return None
    changes = [(f, "right" if truth[f]["lane_index"] > truth[p]["lane_index"] else "left")
               for p, f in zip(frames, frames[1:]) if truth[f]["lane_index"] != truth[p]["lane_index"]]
    events = [(f, event.split()[-1]) for f in sorted(estimate) for event in estimate[f].get("events") or []
              if event in ("lane change left", "lane change right")]
    unmatched, delays, settle = list(events), [], []
    for frame, direction in changes:
        near = [e for e in unmatched if e[1] == direction and abs(e[0] - frame) <= CHANGE_WINDOW_FRAMES]
        if near:
            best = min(near, key=lambda e: abs(e[0] - frame))
            unmatched.remove(best)
            delays.append(best[0] - frame)
        run, settled = 0, None
        for f in frames[frames.index(frame):]:
            run = run + 1 if _boundary_error_px(truth[f], estimate.get(f)) <= SETTLE_PX else 0
            if run == SETTLE_RUN_FRAMES:
                settled = f - SETTLE_RUN_FRAMES + 1 - frame
                break
        settle.append(settled)
    return LaneChangeScore(len(changes), len(delays), delays, len(unmatched), settle)


def score_departures(truth: dict[int, dict], estimate: dict[int, dict],
                     vehicle_width_m: float) -> DepartureScore:
    """See DepartureScore."""
    frames = sorted(truth)
    half = vehicle_width_m / 2

    def over(record: dict[str, Any]) -> str | None:
        offset, width = record.get("offset_m"), record.get("lane_width_m")
        if offset is None or width is None:
            return None
        return "left" if offset - half <= -width / 2 else "right" if offset + half >= width / 2 else None

    onsets = []
    for previous, frame in zip(frames, frames[1:]):
        side = over(truth[frame])
        changed = truth[frame].get("lane_index") != truth[previous].get("lane_index")
        if side is not None and side != over(truth[previous]) and not changed:
            onsets.append((frame, side))
    warned = {f: (estimate.get(f) or {}).get("departure") for f in frames}
    leads: list[float | None] = []
    for frame, side in onsets:
        start = None
        for f in reversed(frames[: frames.index(frame) + 1]):
            if warned[f] != side:
                break
            start = f
        leads.append(None if start is None else truth[frame]["time_s"] - truth[start]["time_s"])
    false_warnings = 0
    for previous, frame in zip(frames, frames[1:]):
        side = warned[frame]
        if side is None or side == warned[previous]:
            continue
        horizon = truth[frame]["time_s"] + WARNING_HORIZON_S
        if over(truth[frame]) != side and not any(f >= frame and truth[f]["time_s"] <= horizon and s == side
                                                  for f, s in onsets):
            false_warnings += 1
    return DepartureScore(len(onsets), leads, false_warnings)


def curvature_lag(truth: dict[int, dict], estimate: dict[int, dict]) -> float | None:
    """Delay (frames) of the estimated curvature behind the truth: the shift maximizing their
    cross-correlation (mean removed), refined by a parabola through the peak; None when the
    truth's curvature does not change or too few frames are detected."""
    frames = sorted(truth)
    true = np.array([float(truth[f].get("curvature_1pm") or 0.0) for f in frames])
    values = [_value(estimate.get(f), "curvature_1pm") for f in frames]
    known = np.array([v is not None for v in values])
    if known.sum() < 4 * MAX_LAG_FRAMES or np.ptp(true) < 1e-4:
        return None
    est = np.array([v if v is not None else 0.0 for v in values])
    true_c, est_c = true - true[known].mean(), np.where(known, est - est[known].mean(), 0.0)
    lags = np.arange(-MAX_LAG_FRAMES, MAX_LAG_FRAMES + 1)
    n = len(frames)
    scores = np.array([np.dot(est_c[max(k, 0): n + min(k, 0)], true_c[max(-k, 0): n - max(k, 0)])
                       for k in lags.tolist()])
    peak = int(np.argmax(scores))
    if 0 < peak < len(lags) - 1:
        a, b, c = scores[peak - 1: peak + 2]
        shift = 0.5 * (a - c) / (a - 2 * b + c) if a - 2 * b + c else 0.0
        return float(lags[peak] + shift)
    return float(lags[peak])


def evaluate(truth_records: Iterable[dict[str, Any]], telemetry_records: Iterable[dict[str, Any]], *,
             row_step: int = TELEMETRY_ROW_STEP, vehicle_width_m: float = DEFAULT_VEHICLE_WIDTH_M) -> EvalReport:
    """Score telemetry against ground truth; see the module docstring for the matching rules."""
    truth, estimate = _by_frame(truth_records), _by_frame(telemetry_records)
    if not truth:
        raise ValueError("the ground truth has no records")
    detected = sum(1 for f in truth if estimate.get(f, {}).get("detected"))

    errors: dict[str, dict[str, list[float]]] = {lane: {"near": [], "far": []} for lane in LANES}
    per_frame_accuracy = []
    judged: list[tuple[float, bool]] = []  # (confidence, lane right) per frame
    lane_counts = {lane: {"fp": 0, "pred": 0, "fn": 0, "gt": 0} for lane in LANES}
    for frame, t in truth.items():
        rows = t.get("rows") or []
        height = max(rows) + 1 if rows else 0
        e = estimate.get(frame)
        samples = set(rows[::row_step])
        frame_hits = frame_total = 0
        right = bool(e is not None and e.get("detected"))  # every lane of the truth matched
        for lane in LANES:
            true_pts = lane_points(t, lane)
            est_pts = lane_points(e, lane) if e is not None and e.get("detected") else {}
            for row in true_pts.keys() & est_pts.keys():
                field = "near" if row >= height - NEAR_FIELD_ROWS else "far"
                errors[lane][field].append(est_pts[row] - true_pts[row])
            sampled = [row for row in true_pts if row in samples]
            hits = sum(1 for row in sampled if row in est_pts
                       and abs(est_pts[row] - true_pts[row]) <= TUSIMPLE_PIXEL_THRESHOLD)
            frame_hits, frame_total = frame_hits + hits, frame_total + len(sampled)
            matched = bool(sampled) and hits >= TUSIMPLE_MATCH_FRACTION * len(sampled)
            right = right and (matched or not sampled)
            counts = lane_counts[lane]
            if sampled:
                counts["gt"] += 1
                counts["fn"] += not matched
            if est_pts:
                counts["pred"] += 1
                counts["fp"] += not matched
        if frame_total:
            per_frame_accuracy.append(frame_hits / frame_total)
        if e is not None:
            judged.append((float(e.get("confidence") or 0.0), right))

    curvature = _pairs(truth, estimate, "curvature_1pm")
    radius = [(est, true) for est, true in _pairs(truth, estimate, "radius_m") if true < RADIUS_EVAL_MAX_M]
    signs = [np.sign(est) == np.sign(true) for est, true in curvature
             if abs(true) > 1 / SIGN_EVAL_MAX_M]
    offsets = _pairs(truth, estimate, "offset_m")
    widths = _pairs(truth, estimate, "lane_width_m")
    jitter = []
    for frame in sorted(truth):
        now, nxt = estimate.get(frame), estimate.get(frame + 1)
        est_a, est_b = _value(now, "offset_m"), _value(nxt, "offset_m")
        if est_a is not None and est_b is not None and frame + 1 in truth:
            jitter.append((est_b - est_a) - (truth[frame + 1]["offset_m"] - truth[frame]["offset_m"]))

    return EvalReport(
        frames=len(truth),
        detection_rate=detected / len(truth),
        x_error_px={lane: {f: Stat.of(v) for f, v in fields.items()} for lane, fields in errors.items()},
        tusimple_accuracy=float(np.mean(per_frame_accuracy)) if per_frame_accuracy else None,
        tusimple_lanes={
            lane: LaneScore(c["fp"] / c["pred"] if c["pred"] else None, c["fn"] / c["gt"] if c["gt"] else None)
            for lane, c in lane_counts.items()
        },
        curvature_error_1pm=Stat.of(est - true for est, true in curvature),
        radius_rel_error=Stat.of((min(est, MAX_RADIUS_M) - true) / true for est, true in radius),
        curvature_sign_agreement=float(np.mean(signs)) if signs else None,
        offset_error_m=Stat.of(est - true for est, true in offsets),
        lane_width_error_m=Stat.of(est - true for est, true in widths),
        offset_jitter_m=float(np.sqrt(np.mean(np.square(jitter)))) if jitter else None,
        curvature_lag_frames=curvature_lag(truth, estimate),
        lane_changes=score_lane_changes(truth, estimate),
        departures=score_departures(truth, estimate, vehicle_width_m),
        confidence=reliability(judged),
    )


def _fmt(value: float | None, digits: int = 3) -> str:
    return "n/a" if value is None else f"{value:.{digits}g}"


def _listed(values: Iterable[object]) -> str:
    """Values as a list for people: `3, 5, none` (`none` for a missing one), or `none` for no values."""
    return ", ".join("none" if value is None else str(value) for value in values) or "none"


def format_report(report: EvalReport) -> str:
    """A readable table of the report."""
    lines = [f"frames                      {report.frames}",
             f"detection rate              {report.detection_rate:.2%}"]
    for lane in LANES:
        for field in ("near", "far"):
            s = report.x_error_px[lane][field]
            lines.append(f"{lane:>5} x error {field:<4} px      median {_fmt(s.median)}  p95 {_fmt(s.p95)}  (n={s.count})")
    accuracy = report.tusimple_accuracy
    lines.append(f"TuSimple accuracy           {'n/a' if accuracy is None else f'{accuracy:.2%}'}")
    for lane in LANES:
        score = report.tusimple_lanes[lane]
        lines.append(f"{lane:>5} lane FP / FN           {_fmt(score.false_positive_rate)} / {_fmt(score.false_negative_rate)}")
    rows = (("curvature error 1/m", report.curvature_error_1pm),
            (f"radius rel. error (R<{RADIUS_EVAL_MAX_M:g})", report.radius_rel_error),
            ("offset error m", report.offset_error_m),
            ("lane width error m", report.lane_width_error_m))
    for label, s in rows:
        lines.append(f"{label:<28}median {_fmt(s.median)}  p95 {_fmt(s.p95)}  (n={s.count})")
    sign = report.curvature_sign_agreement
    lines.append(f"curvature sign (R<{SIGN_EVAL_MAX_M:g})      {'n/a' if sign is None else f'{sign:.2%}'}")
    lines.append(f"offset jitter m (rms)       {_fmt(report.offset_jitter_m)}")
    lines.append(f"curvature lag frames        {_fmt(report.curvature_lag_frames, 2)}")
    changes = report.lane_changes
    if changes is not None:
        lines.append(f"lane changes                {changes.reported}/{changes.truth} reported, delays"
                     f" {_listed(changes.delays_frames)} frames, {changes.spurious} spurious, settled after"
                     f" {_listed(changes.settle_frames)} frames")
    departures = report.departures
    bins = ", ".join(f"{b.low:.1f}-{b.high:.1f}: {b.share_right:.0%} of {b.frames}" for b in report.confidence or [])
    lines.append(f"confidence -> share right   {bins or 'n/a'}")
    if departures is not None:
        leads = _listed(None if lead is None else f"{lead:.2f}" for lead in departures.leads_s)
        warned = f", warned {leads} s before" if departures.leads_s else ""
        lines.append(f"departure warnings          {counted(departures.onsets, 'wheel crossing')}{warned},"
                     f" {departures.false_warnings} false")
    failures = report.failures()
    lines.append("targets                     " + ("all met" if not failures else "MISSED: " + "; ".join(failures)))
    return "\n".join(lines)

"""Benchmark harness behind `lanetrack bench`: how fast the pipeline runs here, and what the codec allows.

Frames are decoded into (shared) memory first, so the processing figures hold nothing but the
pipeline; each repeat runs one parallel runner, reset, over all of them through the run loop
(tracking and overlay included, no sinks). The optional
end-to-end figures time, in the same run, decoding alone, a decode-to-encode copy with no
processing and `lanetrack process` itself: ratios taken in one run survive the drift of absolute
times on a shared machine, absolute numbers do not.
"""

from __future__ import annotations

import gc
import json
import os
import platform
import resource
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from importlib import metadata
from pathlib import Path
from typing import Any

import cv2
import imageio_ffmpeg
import numpy as np

from lanetrack.config import LanetrackConfig
from lanetrack.engine.runner import tree_cpu_s, usable_cores
from lanetrack.engine.session import Session
from lanetrack.engine.workers import SharedFrames, proc_memory_mb
from lanetrack.frame import STAGES, FrameResult
from lanetrack.io.video import VideoError, VideoInfo, VideoSink, probe, read_frames
from lanetrack.outputs.sinks import ANNOTATED
from lanetrack.sources.files import frames_in_memory
from lanetrack.text import counted
from lanetrack.tools.yardsticks import Yardsticks, measure_yardsticks

DEFAULT_FRAMES = 250  # the 7 s Udacity clip whole; ~0.7 GB of 1280x720 frames in memory
DEFAULT_REPEAT = 5
JPEG_REFERENCE_QUALITY = 80  # the machine's speed: the time of one full-size quality-80 JPEG
JPEG_REFERENCE_ROUNDS, JPEG_REFERENCE_ENCODES = 5, 10
END_TO_END_ROUNDS = 3  # decode / copy / process interleaved, so drift hits all three alike
TAIL_PERCENTILE = 95
LIBRARIES = ("numpy", "filterpy", "rerun-sdk", "imageio-ffmpeg")
MIB_PER_KIB = 1 / 1024
MIB_PER_BYTE = 1 / (1024 * 1024)
# ru_maxrss counts bytes on macOS and kibibytes on Linux.
MAXRSS_TO_MIB = MIB_PER_BYTE if sys.platform == "darwin" else MIB_PER_KIB

# Runs `lanetrack process` on the bench input (same frames, config and encoder), writing the MP4 given.
ProcessRunner = Callable[[Path], None]


@dataclass(frozen=True)
class StageStats:
    """Per-frame milliseconds of one stage (or of the whole frame) over all frames of all repeats."""

    median_ms: float
    p95_ms: float
    share: float  # of the summed processing time: where the time goes


@dataclass(frozen=True)
class Memory:
    """Resident memory (MiB) of this process plus what its prepare workers hold privately (the
    shared frames they read are in this process's), after each repeat; `peak_mb` adds the largest
    of those worker figures to this process's peak. The decoded frames are most of it; a flat
    `after_repeat` means no leak."""

    after_decode_mb: float | None
    peak_mb: float
    after_repeat_mb: tuple[float | None, ...]
    growth_mb: float | None  # the trend over the repeats (least-squares line, first to last), not noise


@dataclass(frozen=True)
class Machine:
    """What the figures were measured on; they mean little without it."""

    cpu: str
    cores: int | None
    usable_cores: int
    opencv_threads: int  # OpenCV's own default; a parallel runner sets it to 1 meanwhile
    python: str
    platform: str
    opencv: str
    ffmpeg: str
    libraries: dict[str, str | None]
    # the machine's speed before and after the repeats: one JPEG_REFERENCE_QUALITY JPEG of the first frame,
    # single-threaded (this shared machine's speed drifts by 2x; normalize figures by it)
    jpeg_ms_before: float
    jpeg_ms_after: float
    # the share of the machine's CPU time the hypervisor ran other guests on during the repeats
    # (/proc/stat steal; None where unknown): a virtual machine's cores are not all ours
    steal_percent: float | None


@dataclass(frozen=True)
class RerunCost:
    """What streaming to Rerun costs per frame (`--rerun`): CPU of the sink's write-behind thread
    (encoding and logging; the frame loop itself only queues the frame) and the recording's size."""

    frames: int
    cpu_median_ms: float
    cpu_p95_ms: float
    cpu_mean_ms: float
    kib_per_frame: float


@dataclass(frozen=True)
class EndToEnd:
    """Frames per second from opening the input to a finished MP4 (median over rounds)."""

    frames: int
    rounds: int
    codec: str
    preset: str
    crf: int
    decode_fps: float  # the reader alone: the ceiling of anything that reads the file
    copy_fps: float  # reader into encoder, no processing: the ceiling of `process`
    process_fps: float
    process_vs_copy: float  # median of per-round process_fps / copy_fps
    # CPU ms a frame (user + system of every process: the ffmpeg decoder and encoder, the runner's
    # workers), median over the rounds; and what `process` costs a fleet
    decode_cpu_ms: float
    copy_cpu_ms: float
    process_cpu_ms: float
    core_hours_per_video_hour: float  # of `process`: cores busy per video played in real time
    ffmpeg: Yardsticks  # ffmpeg alone on one thread on the same frames, in the same rounds


@dataclass(frozen=True)
class BenchResult:
    """One `lanetrack bench` run. `to_dict()` is its JSON form, `format_table()` the readable one."""

    input: str
    config: str
    width: int
    height: int
    frames: int
    repeat: int
    setup_ms: float  # time to build the pipeline (camera maps, tracker) and start the workers; not in the FPS
    threads: int  # cores the runner ran on: this thread, plus threads - 1 prepare worker processes
    stages: dict[str, StageStats]
    frame: StageStats  # the sum of the stages, per frame: one frame's latency
    seconds_per_repeat: tuple[float, ...]  # wall time of the run over all frames, per repeat
    fps_per_repeat: tuple[float, ...]  # frames / seconds_per_repeat
    fps: float  # median of fps_per_repeat: the processing-only figure
    latency_fps: float  # 1000 / mean frame latency: what one frame at a time, no overlap, would give
    cpu_ms: float  # CPU (user + system, all threads and worker processes) per frame over the repeats
    memory: Memory
    machine: Machine
    end_to_end: EndToEnd | None = None
    rerun: RerunCost | None = None

    def to_json(self) -> str:
        return json.dumps(asdict(self), allow_nan=False, indent=2)

    def to_dict(self) -> dict[str, Any]:
        """The JSON-native form (lists where the dataclass has tuples), equal to its own round trip."""
        return json.loads(self.to_json())


def rss_mb() -> float | None:
    """Current resident set size (Linux; None where there is no /proc)."""
    return proc_memory_mb("/proc/self/status", "VmRSS")


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * MAXRSS_TO_MIB


def cpu_s() -> float:
    """User + system CPU seconds of this process so far (all its threads)."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def cpu_ticks() -> tuple[int, int] | None:
    """(steal, total) CPU time of the whole machine so far, in clock ticks, from /proc/stat
    (Linux); None where there is no /proc."""
    try:
        with open("/proc/stat", encoding="ascii") as stat:
            fields = stat.readline().split()
    except OSError:
        return None
    # user nice system idle iowait irq softirq steal (guest time is already counted in user)
    ticks = [int(value) for value in fields[1:9]]
    return (ticks[7] if len(ticks) > 7 else 0), sum(ticks)


def steal_percent(before: tuple[int, int] | None, after: tuple[int, int] | None) -> float | None:
    """The share of CPU time stolen by the hypervisor between two `cpu_ticks` readings."""
    if before is None or after is None or after[1] <= before[1]:
        return None
    return 100.0 * (after[0] - before[0]) / (after[1] - before[1])


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(distribution: str) -> str | None:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def jpeg_reference_ms(frame: np.ndarray) -> float:
    """Milliseconds to encode `frame` as a JPEG_REFERENCE_QUALITY JPEG (best of JPEG_REFERENCE_ROUNDS): a
    fixed single-threaded workload that tells how fast the machine is running right now."""
    rounds = []
    for _ in range(JPEG_REFERENCE_ROUNDS):
        started = time.perf_counter()
        for _ in range(JPEG_REFERENCE_ENCODES):
            cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, JPEG_REFERENCE_QUALITY])
        rounds.append((time.perf_counter() - started) / JPEG_REFERENCE_ENCODES * 1e3)
    return min(rounds)


def machine_info(jpeg_ms_before: float, jpeg_ms_after: float, steal: float | None) -> Machine:
    return Machine(
        cpu=_cpu_model(),
        cores=os.cpu_count(),
        usable_cores=usable_cores(),
        opencv_threads=cv2.getNumThreads(),
        python=platform.python_version(),
        platform=platform.platform(),
        opencv=cv2.__version__,
        ffmpeg=imageio_ffmpeg.get_ffmpeg_version(),
        libraries={name: _version(name) for name in LIBRARIES},
        jpeg_ms_before=jpeg_ms_before,
        jpeg_ms_after=jpeg_ms_after,
        steal_percent=steal,
    )


def decode_shared(path: Path | str, *, limit: int) -> tuple[VideoInfo, SharedFrames]:
    """The first `limit` frames of a video, in memory (so processing is timed without the decoder):
    shared memory, where a runner's prepare workers read them without a copy."""
    info, frames = read_frames(path, limit=limit)
    try:
        shared = SharedFrames(frames, (info.height, info.width, 3), limit)
    finally:
        frames.close()
    if not len(shared):
        shared.close()
        raise VideoError(f"no frames decoded from {path}")
    return info, shared


def _stage_ms(result: FrameResult) -> list[float]:
    return [result.timings_ms[stage] for stage in STAGES]


def _stats(values: np.ndarray, total: float) -> StageStats:
    return StageStats(median_ms=float(np.median(values)),
                      p95_ms=float(np.percentile(values, TAIL_PERCENTILE)),
                      share=float(values.sum() / total))


def memory_trend_mb(after_repeat: list[float]) -> float | None:
    """Growth from the first repeat to the last along the least-squares line: a leak rises
    steadily, while allocator noise (a few MiB up and down between repeats) averages out."""
    if len(after_repeat) < 2:
        return 0.0 if after_repeat else None
    slope = np.polyfit(np.arange(len(after_repeat)), after_repeat, 1)[0]
    return float(slope * (len(after_repeat) - 1))


def measure_processing(path: Path | str, config: LanetrackConfig, *, frames: int = DEFAULT_FRAMES,
                       repeat: int = DEFAULT_REPEAT, threads: int | None = None) -> BenchResult:
    """Run the whole per-frame work (the run loop's results with their drawing, as `process`
    computes them) `repeat` times over the first `frames` frames of `path`, decoded into (shared)
    memory first. One runner serves all repeats, reset before each, so its prepare workers start
    once, outside the timing."""
    clock = time.perf_counter
    info, shared = decode_shared(path, limit=frames)
    with shared:
        gc.collect()
        after_decode = rss_mb()
        jpeg_ms_before = jpeg_reference_ms(shared[0])
        ticks_before = cpu_ticks()
        wall_s, after_repeat, timings = [], [], []
        loop_cpu_s = workers_peak_mb = 0.0
        started = clock()
        session = Session(config, info, threads=threads, runner=True, shared=shared)
        with session:
            session.reset()  # makes the annotator: a set-up cost, not the first repeat's
            setup_s = clock() - started
            for _ in range(repeat):
                session.reset()
                looping, cpu_before = clock(), cpu_s() + _workers_cpu_s(session)
                frames_done = session.results(frames_in_memory(shared, info.fps), needs=ANNOTATED)
                rows = [_stage_ms(result) for result in frames_done]
                wall_s.append(clock() - looping)
                loop_cpu_s += cpu_s() + _workers_cpu_s(session) - cpu_before
                timings += rows
                gc.collect()
                own, workers = rss_mb(), _workers_private_mb(session)
                after_repeat.append(None if own is None else own + workers)
                workers_peak_mb = max(workers_peak_mb, workers)
            peak_mb = peak_rss_mb() + workers_peak_mb
        count = len(shared)
        machine = machine_info(jpeg_ms_before, jpeg_reference_ms(shared[0]), steal_percent(ticks_before, cpu_ticks()))
    per_stage = np.asarray(timings, dtype=np.float64)
    per_frame = per_stage.sum(axis=1)
    total = float(per_frame.sum())
    fps_per_repeat = tuple(count / seconds for seconds in wall_s)
    known = [mb for mb in after_repeat if mb is not None]
    return BenchResult(
        input=str(path), config=config.name, width=info.width, height=info.height,
        frames=count, repeat=repeat, threads=session.threads,
        setup_ms=setup_s * 1e3,
        stages={stage: _stats(per_stage[:, column], total) for column, stage in enumerate(STAGES)},
        frame=_stats(per_frame, total),
        seconds_per_repeat=tuple(wall_s),
        fps_per_repeat=fps_per_repeat,
        fps=statistics.median(fps_per_repeat),
        latency_fps=1e3 / float(per_frame.mean()),
        cpu_ms=loop_cpu_s / (count * repeat) * 1e3,
        memory=Memory(after_decode_mb=after_decode, peak_mb=peak_mb, after_repeat_mb=tuple(after_repeat),
                      growth_mb=memory_trend_mb(known)),
        machine=machine,
    )


def _workers_cpu_s(session: Session) -> float:
    return sum(usage.cpu_s for usage in session.worker_usage())


def _workers_private_mb(session: Session) -> float:
    return sum(usage.private_mb or 0.0 for usage in session.worker_usage())


def _decode_only(path: Path | str, limit: int | None) -> None:
    _, frames = read_frames(path, limit=limit)
    try:
        for _ in frames:
            pass
    finally:
        frames.close()


def _copy(path: Path | str, target: Path, config: LanetrackConfig, limit: int | None) -> None:
    """Decode and re-encode with the encoder settings of `process`, touching no pixel."""
    out = config.output
    info, frames = read_frames(path, limit=limit)
    try:
        with VideoSink(target, info, codec=out.codec, preset=out.preset, crf=out.crf, overwrite=True) as sink:
            for frame in frames:
                sink.write(frame)
    finally:
        frames.close()


def _timed(action: Callable[[], None]) -> tuple[float, float]:
    """Wall seconds and CPU seconds (this process and its children, once ended) of `action()`."""
    started, cpu_started = time.perf_counter(), tree_cpu_s()
    action()
    return time.perf_counter() - started, tree_cpu_s() - cpu_started


def measure_end_to_end(path: Path | str, config: LanetrackConfig, *, frames: int, process: ProcessRunner,
                       rounds: int = END_TO_END_ROUNDS) -> EndToEnd:
    """Time decode only, a no-processing copy and `process` on the same `frames` frames, and
    ffmpeg alone on one thread, interleaved: FPS and CPU a frame of each."""
    runs: dict[str, list[tuple[float, float]]] = {"decode": [], "copy": [], "process": []}
    sticks = []
    with tempfile.TemporaryDirectory(prefix="lanetrack-bench-") as scratch:
        copy_target, process_target = Path(scratch, "copy.mp4"), Path(scratch, "process.mp4")
        for _ in range(rounds):
            runs["decode"].append(_timed(lambda: _decode_only(path, frames)))
            runs["copy"].append(_timed(lambda: _copy(path, copy_target, config, frames)))
            runs["process"].append(_timed(lambda: process(process_target)))
            sticks.append(measure_yardsticks(path, config, frames))
    fps = {name: [frames / wall_s for wall_s, _ in timed] for name, timed in runs.items()}
    cpu_ms = {name: statistics.median(1e3 * cpu_s / frames for _, cpu_s in timed) for name, timed in runs.items()}
    out = config.output
    return EndToEnd(
        frames=frames, rounds=rounds, codec=out.codec, preset=out.preset, crf=out.crf,
        decode_fps=statistics.median(fps["decode"]), copy_fps=statistics.median(fps["copy"]),
        process_fps=statistics.median(fps["process"]),
        process_vs_copy=statistics.median(p / c for p, c in zip(fps["process"], fps["copy"])),
        decode_cpu_ms=cpu_ms["decode"], copy_cpu_ms=cpu_ms["copy"], process_cpu_ms=cpu_ms["process"],
        core_hours_per_video_hour=cpu_ms["process"] * probe(path).fps / 1e3,
        ffmpeg=Yardsticks(frames=frames, decode_cpu_ms=statistics.median(s.decode_cpu_ms for s in sticks),
                          transcode_cpu_ms=statistics.median(s.transcode_cpu_ms for s in sticks)),
    )


def measure_rerun(path: Path | str, config: LanetrackConfig, *, frames: int) -> RerunCost:
    """Run the pipeline over the first `frames` frames, recording them to a temporary .rrd with
    the default image settings, and report the sink's per-frame CPU and the size per frame."""
    from lanetrack.outputs.rerun_sink import RerunSink  # the only module that imports rerun; optional here

    info, shared = decode_shared(path, limit=frames)
    with shared, tempfile.TemporaryDirectory(prefix="lanetrack-bench-") as scratch:
        target = Path(scratch, "bench.rrd")
        session = Session(config, info, threads=None, shared=shared)
        sink = RerunSink(config, session.pipeline.birdseye, save=target)
        session.add(sink)
        session.run(frames_in_memory(shared, info.fps))
        size = target.stat().st_size
    cpu = np.asarray(sink.log_cpu_ms)
    return RerunCost(frames=len(cpu), cpu_median_ms=float(np.median(cpu)),
                     cpu_p95_ms=float(np.percentile(cpu, TAIL_PERCENTILE)), cpu_mean_ms=float(cpu.mean()),
                     kib_per_frame=size / len(cpu) / 1024)


def run_bench(path: Path | str, config: LanetrackConfig, *, frames: int = DEFAULT_FRAMES,
              repeat: int = DEFAULT_REPEAT, threads: int | None = None, process: ProcessRunner | None = None,
              rounds: int = END_TO_END_ROUNDS, rerun: bool = False) -> BenchResult:
    """Processing figures, plus the end-to-end ones when given a way to run `process`, plus the
    Rerun logging cost when `rerun`.

    The decoded frames are released before the end-to-end part, so it runs in normal memory.
    """
    result = measure_processing(path, config, frames=frames, repeat=repeat, threads=threads)
    if process is not None:
        result = replace(result, end_to_end=measure_end_to_end(path, config, frames=result.frames,
                                                               process=process, rounds=rounds))
    if rerun:
        result = replace(result, rerun=measure_rerun(path, config, frames=result.frames))
    return result


def _mb(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.0f}"


def format_table(result: BenchResult) -> str:
    """The human-readable report (docs/performance.md, "Reading `lanetrack bench`", explains it)."""
    m, mem = result.machine, result.memory
    libraries = ", ".join(f"{name} {version or 'missing'}" for name, version in m.libraries.items())
    lines = [
        f"lanetrack bench: {result.input} ({result.width}x{result.height}, config {result.config})",
        (f"  {counted(result.frames, 'frame')} in shared memory x {counted(result.repeat, 'repeat')}, one runner"
         f" reset before each (setup {result.setup_ms:.0f} ms with its workers, not timed)"),
        f"machine: {m.cpu}; {m.usable_cores}/{m.cores} cores usable, OpenCV {counted(m.opencv_threads, 'thread')}",
        f"  python {m.python}, opencv {m.opencv}, ffmpeg {m.ffmpeg}, {libraries}",
        (f"  speed: a quality-{JPEG_REFERENCE_QUALITY} JPEG of the first frame took {m.jpeg_ms_before:.2f} ms before the"
         f" repeats, {m.jpeg_ms_after:.2f} ms after"
         + ("" if m.steal_percent is None else f"; steal {m.steal_percent:.0f}% of the machine's CPU time meanwhile")),
        "",
        f"{'stage':<12}{'median ms':>11}{'p95 ms':>10}{'share':>8}",  # per frame, on whichever thread ran it
    ]
    rows = [*result.stages.items(), ("frame (sum)", result.frame)]
    lines += [f"{name:<12}{s.median_ms:>11.2f}{s.p95_ms:>10.2f}{s.share:>8.0%}" for name, s in rows]
    per_repeat = " ".join(f"{fps:.1f}" for fps in result.fps_per_repeat)
    wall_ms = sum(result.seconds_per_repeat) / (result.frames * result.repeat) * 1e3
    growth = "n/a" if mem.growth_mb is None else f"{mem.growth_mb:+.1f}"
    lines += [
        "",
        (f"processing FPS {result.fps:.1f} (median of {per_repeat}) on {counted(result.threads, 'core')};"
         f" one frame at a time {result.latency_fps:.1f}"),
        (f"CPU {result.cpu_ms:.2f} ms a frame over {wall_ms:.2f} ms of wall time"
         f" ({result.cpu_ms / wall_ms:.2f} cores busy)"),
        (f"memory MiB: {_mb(mem.after_decode_mb)} after decode, peak {mem.peak_mb:.0f},"
         f" after each repeat {' '.join(map(_mb, mem.after_repeat_mb))} (trend {growth})"),
    ]
    if (e2e := result.end_to_end) is not None:
        lines += [
            "",
            (f"end to end, {counted(e2e.frames, 'frame')}, {e2e.codec} {e2e.preset} crf {e2e.crf},"
             f" median of {counted(e2e.rounds, 'round')}:"),
            f"  decode only       {e2e.decode_fps:8.1f} FPS, CPU {e2e.decode_cpu_ms:6.2f} ms a frame",
            f"  copy (no work)    {e2e.copy_fps:8.1f} FPS, CPU {e2e.copy_cpu_ms:6.2f} ms a frame",
            (f"  process           {e2e.process_fps:8.1f} FPS, CPU {e2e.process_cpu_ms:6.2f} ms a frame"
             f" = {e2e.process_vs_copy:.2f}x copy's FPS; {e2e.core_hours_per_video_hour:.3f} core-hours an hour of video"),
            (f"  ffmpeg alone, one thread: decode to BGR {e2e.ffmpeg.decode_cpu_ms:.2f} ms a frame, transcode"
             f" {e2e.ffmpeg.transcode_cpu_ms:.2f} (process = {e2e.process_cpu_ms / e2e.ffmpeg.transcode_cpu_ms:.2f}x)"),
        ]
    if (cost := result.rerun) is not None:
        lines += [
            "",
            f"rerun logging, {counted(cost.frames, 'frame')} saved to .rrd (write-behind thread CPU per frame):",
            (f"  median {cost.cpu_median_ms:.2f} ms, p95 {cost.cpu_p95_ms:.2f}, mean {cost.cpu_mean_ms:.2f};"
             f" recording {cost.kib_per_frame:.1f} KiB/frame"),
        ]
    return "\n".join(lines)

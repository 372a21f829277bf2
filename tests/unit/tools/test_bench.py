"""`lanetrack bench`: the structure and internal consistency of its figures (never their speed,
which the command measures and the machine decides)."""

from __future__ import annotations

import argparse
import json
import math
import statistics
from pathlib import Path

import pytest
from lanetrack_cli.commands import bench as bench_command
from lanetrack_cli.commands import process as process_command

from lanetrack.engine.runner import ParallelRunner, usable_cores
from lanetrack.errors import LanetrackError
from lanetrack.frame import STAGES
from lanetrack.io.video import VideoSink, probe
from lanetrack.tools.bench import (
    BenchResult,
    cpu_ticks,
    format_table,
    measure_processing,
    memory_trend_mb,
    steal_percent,
)
from tests.support.reference import SYNTHETIC_CONFIG, synthetic_frames

CLIP_FRAMES = 6
BENCH_FRAMES = 4
BENCH_REPEAT = 2


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    """A short clip of the synthetic road, encoded like any input."""
    info, frames = synthetic_frames(CLIP_FRAMES)
    path = tmp_path_factory.mktemp("bench") / "synthetic.mp4"
    with VideoSink(path, info, preset="ultrafast") as sink:
        for frame in frames:
            sink.write(frame)
    return path


@pytest.fixture(scope="module")
def result(clip) -> BenchResult:
    return measure_processing(clip, SYNTHETIC_CONFIG, frames=BENCH_FRAMES, repeat=BENCH_REPEAT)


def _positive(value: float) -> bool:
    return math.isfinite(value) and value > 0


def check_processing(result: BenchResult, *, frames: int, repeat: int) -> None:
    assert (result.frames, result.repeat) == (frames, repeat)
    assert list(result.stages) == list(STAGES)
    for stats in (*result.stages.values(), result.frame):
        assert _positive(stats.median_ms) and _positive(stats.p95_ms)
        assert stats.p95_ms >= stats.median_ms
    assert math.isclose(sum(s.share for s in result.stages.values()), 1.0)
    assert result.frame.share == pytest.approx(1.0)
    assert len(result.seconds_per_repeat) == len(result.fps_per_repeat) == repeat
    for seconds, fps in zip(result.seconds_per_repeat, result.fps_per_repeat, strict=True):
        assert fps == pytest.approx(frames / seconds)
    assert result.fps == statistics.median(result.fps_per_repeat)
    assert _positive(result.latency_fps) and _positive(result.setup_ms)
    memory = result.memory
    assert len(memory.after_repeat_mb) == repeat
    assert _positive(memory.peak_mb) and all(_positive(mb) for mb in memory.after_repeat_mb)
    assert memory.growth_mb == pytest.approx(memory_trend_mb(list(memory.after_repeat_mb)))
    assert _positive(result.cpu_ms)
    machine = result.machine
    assert machine.cores >= 1 and machine.usable_cores >= 1 and machine.opencv_threads >= 1
    assert machine.opencv and machine.python and machine.libraries["numpy"]
    assert _positive(machine.jpeg_ms_before) and _positive(machine.jpeg_ms_after)
    assert machine.steal_percent is None or 0.0 <= machine.steal_percent <= 100.0


def test_steal_share_between_two_readings() -> None:
    assert steal_percent((10, 1000), (60, 1200)) == pytest.approx(25.0)
    assert steal_percent(None, (60, 1200)) is None and steal_percent((10, 1000), (10, 1000)) is None
    ticks = cpu_ticks()
    if ticks is not None:  # Linux: a real reading, steal within the total
        assert 0 <= ticks[0] <= ticks[1]


def test_memory_trend_tells_a_leak_from_noise() -> None:
    assert memory_trend_mb([641, 643, 641, 643, 644, 641, 644, 641, 643, 642]) == pytest.approx(0.0, abs=1.5)
    assert memory_trend_mb([600, 610, 620, 630]) == pytest.approx(30.0)
    assert memory_trend_mb([600]) == 0.0 and memory_trend_mb([]) is None


@pytest.mark.slow
def test_processing_figures_are_consistent(result) -> None:
    check_processing(result, frames=BENCH_FRAMES, repeat=BENCH_REPEAT)
    assert result.threads == usable_cores()
    assert result.end_to_end is None
    assert (result.width, result.height) == SYNTHETIC_CONFIG.perspective.reference_size


@pytest.mark.slow
def test_each_repeat_runs_every_frame_once_through_one_reset_runner(clip, monkeypatch) -> None:
    engines, calls, boundaries = set(), [], []
    original = ParallelRunner.results

    def counting(runner, frames):
        engines.add(id(runner))
        for result in original(runner, frames):
            calls.append(result.index)
            boundaries.append((result.left_x, result.right_x))
            yield result

    monkeypatch.setattr(ParallelRunner, "results", counting)
    measure_processing(clip, SYNTHETIC_CONFIG, frames=BENCH_FRAMES, repeat=BENCH_REPEAT)
    assert calls == list(range(BENCH_FRAMES)) * BENCH_REPEAT
    assert len(engines) == 1  # its workers start once, outside the timing
    assert boundaries[:BENCH_FRAMES] * BENCH_REPEAT == boundaries  # reset: every repeat is the first


@pytest.mark.slow
def test_json_and_table(result) -> None:
    data = result.to_dict()
    assert data["stages"]["threshold"]["median_ms"] == result.stages["threshold"].median_ms
    assert data["fps_per_repeat"] == list(result.fps_per_repeat) and data["fps"] == result.fps > 0
    assert data["memory"]["after_repeat_mb"] == list(result.memory.after_repeat_mb)
    assert data["machine"]["cpu"] == result.machine.cpu
    table = format_table(result)
    for label in (*STAGES, "frame", "processing FPS", "memory", "machine"):
        assert label in table
    assert "end to end" not in table


@pytest.mark.slow
def test_rerun_cost_is_measured_per_frame(clip, tmp_path, capsys) -> None:
    args = _args(str(clip), "--frames", "3", "--repeat", "1", "--rerun", "--json", str(tmp_path / "b.json"))
    assert args.run(args) == 0
    cost = json.loads((tmp_path / "b.json").read_text(encoding="utf-8"))["rerun"]
    assert cost["frames"] == 3
    assert 0 < cost["cpu_median_ms"] <= cost["cpu_p95_ms"] and _positive(cost["cpu_mean_ms"])
    assert 1 < cost["kib_per_frame"] < 150  # compressed images: far below raw frames
    assert "rerun logging, 3 frames" in capsys.readouterr().out


@pytest.mark.slow
def test_real_clip(udacity_clip, udacity_config) -> None:
    check_processing(measure_processing(udacity_clip, udacity_config, frames=BENCH_FRAMES, repeat=1),
                     frames=BENCH_FRAMES, repeat=1)


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="lanetrack")
    bench_command.add_parser(parser.add_subparsers())
    return parser.parse_args(["bench", *argv])


@pytest.mark.slow
def test_command_end_to_end_writes_json(clip, tmp_path, capsys) -> None:
    target = tmp_path / "out" / "bench.json"
    args = _args(str(clip), "--frames", "3", "--repeat", "1", "--end-to-end", "--json", str(target))
    assert args.run(args) == 0
    data = json.loads(target.read_text(encoding="utf-8"))
    e2e = data["end_to_end"]
    assert e2e["frames"] == data["frames"] == 3
    for key in ("decode_fps", "copy_fps", "process_fps", "process_vs_copy", "decode_cpu_ms", "copy_cpu_ms",
                "process_cpu_ms", "core_hours_per_video_hour"):
        assert _positive(e2e[key])
    # CPU of every process: ffmpeg decodes in its own, so even decoding alone costs this one CPU
    assert e2e["copy_cpu_ms"] > e2e["ffmpeg"]["decode_cpu_ms"] > 0 and e2e["ffmpeg"]["transcode_cpu_ms"] > 0
    assert e2e["core_hours_per_video_hour"] == pytest.approx(e2e["process_cpu_ms"] * probe(clip).fps / 1e3)
    assert (e2e["preset"], e2e["crf"]) == ("veryfast", 23)  # the Udacity preset's encoder settings
    out = capsys.readouterr().out
    assert "x copy" in out and "core-hours an hour of video" in out and f"wrote {target}" in out
    assert "lanes found" not in out  # `process`'s own summary is not mixed into the table


def test_process_runs_with_the_bench_frames_and_config(clip, tmp_path) -> None:
    output = tmp_path / "process.mp4"
    config = SYNTHETIC_CONFIG.model_copy(update={"output": SYNTHETIC_CONFIG.output.model_copy(update={"crf": 51})})
    bench_command.process_runner(_args(str(clip), "--frames", "2"), config)(output)
    assert probe(output).frame_count == 2
    bench_command.process_runner(_args(str(clip), "--frames", "2"), SYNTHETIC_CONFIG)(tmp_path / "crf23.mp4")
    assert output.stat().st_size < (tmp_path / "crf23.mp4").stat().st_size  # crf 51: the coarsest


def test_the_default_runs_on_the_cores_process_runs_on(clip, tmp_path) -> None:
    args = _args(str(clip), "--frames", "2", "--repeat", "1", "--json", str(tmp_path / "b.json"))
    assert args.run(args) == 0
    assert json.loads((tmp_path / "b.json").read_text(encoding="utf-8"))["threads"] == process_command.PROCESS_THREADS


@pytest.mark.parametrize("option", ["--frames", "--repeat"])
def test_counts_below_one_are_usage_errors(clip, option, capsys) -> None:
    with pytest.raises(SystemExit):
        _args(str(clip), option, "0")
    assert f"argument {option}: must be a whole number of at least 1" in capsys.readouterr().err


def test_missing_input_is_a_user_error(tmp_path) -> None:
    args = _args(str(tmp_path / "absent.mp4"), "--repeat", "1")
    with pytest.raises(LanetrackError, match="not found"):
        args.run(args)

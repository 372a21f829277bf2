"""The command-line application end to end: outputs, summaries and one-line errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest
from lanetrack_cli.cli import main

from lanetrack.config import SAMPLE_VIDEO as SAMPLE
from lanetrack.io.video import probe
from tests.support.paths import P1, PROJECT_ROOT, require
from tests.support.runs import frame_count, wait_for_encoded_frames


def run_cli(*argv: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lanetrack_cli", *argv], capture_output=True, text=True, check=False,
                          cwd=cwd or PROJECT_ROOT, timeout=600)


@pytest.mark.slow
def test_real_clip_gives_full_video_and_telemetry(udacity_clip, tmp_path):
    out, telemetry = tmp_path / "clip.mp4", tmp_path / "clip.jsonl"
    code = main(["process", str(udacity_clip), "-o", str(out), "--telemetry", str(telemetry), "--quiet"])
    assert code == 0
    info = probe(out)
    assert (info.width, info.height, info.fps) == (1280, 720, 25.0)
    assert frame_count(out) == 183
    records = [json.loads(line) for line in telemetry.read_text().splitlines()]
    assert [r["frame"] for r in records] == list(range(183))
    assert all(r["detected"] for r in records)
    assert all(3.2 <= r["lane_width_m"] <= 4.2 for r in records)
    assert all(r["radius_m"] > 300 for r in records)
    assert sum(r["curvature_1pm"] < 0 for r in records) > 150  # the road bends gently left
    assert sorted(r["confidence"] for r in records)[9] >= 0.8  # tracked right: confident (95 % of frames)
    assert all(len(r["left_x"]) == len(r["rows"]) == len(r["right_x"]) for r in records)


def test_no_arguments_processes_the_embedded_sample(tmp_path, capsys):
    os.chdir(tmp_path)
    try:
        assert main(["process", "--frames", "12", "--quiet"]) == 0
    finally:
        os.chdir(PROJECT_ROOT)
    out = tmp_path / "out" / "sample_lanes.mp4"
    assert frame_count(out) == 12
    summary = capsys.readouterr().out
    assert "12 frames, lanes found on 12 (100.0%)" in summary and "FPS" in summary


def test_telemetry_has_no_nan_and_nulls_when_unknown(tmp_path):
    telemetry = tmp_path / "t.jsonl"
    assert main(["process", str(SAMPLE), "-o", str(tmp_path / "o.mp4"), "--telemetry", str(telemetry),
                 "--frames", "5", "--quiet", "--no-tracking"]) == 0
    for line in telemetry.read_text().splitlines():
        assert "NaN" not in line and "Infinity" not in line
        record = json.loads(line)
        assert record["source"] in ("sliding_window", "none")
        assert {"frame", "time_s", "detected", "curvature_1pm", "radius_m", "offset_m", "lane_width_m",
                "confidence", "rows", "left_x", "right_x"} <= set(record)


@pytest.mark.slow
@pytest.mark.parametrize("content, message", [
    (None, "input not found"),
    (b"", "input is empty"),
    (b"not a video at all", "cannot read video"),
])
def test_bad_input_is_one_line_error(tmp_path, content, message):
    source = tmp_path / "input.mp4"
    if content is not None:
        source.write_bytes(content)
    out = tmp_path / "out.mp4"
    result = run_cli("process", str(source), "-o", str(out))
    assert result.returncode == 1
    assert message in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not out.exists() and not list(tmp_path.glob(".*tmp*"))


@pytest.mark.slow
def test_existing_output_needs_overwrite(tmp_path):
    out = tmp_path / "out.mp4"
    out.write_bytes(b"keep me")
    result = run_cli("process", "--frames", "2", "-o", str(out))
    assert result.returncode == 1 and "use --overwrite" in result.stderr
    assert out.read_bytes() == b"keep me"
    assert run_cli("process", "--frames", "2", "-o", str(out), "--overwrite", "--quiet").returncode == 0
    assert frame_count(out) == 2


@pytest.mark.slow
def test_ctrl_c_leaves_a_playable_partial_video(tmp_path):
    out = tmp_path / "long.mp4"
    process = subprocess.Popen([sys.executable, "-m", "lanetrack_cli", "process", str(SAMPLE), "-o", str(out), "--quiet"],
                               cwd=PROJECT_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for_encoded_frames(out, process)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr
    written = int(stderr.split("interrupted: ")[1].split(" frames")[0])
    partial = tmp_path / "long.partial.mp4"
    assert not out.exists() and partial.exists()
    assert 0 < written < 250
    assert frame_count(partial) == written


def test_config_show_and_bad_override(capsys):
    assert main(["config", "show", "--set", "search.margin=77"]) == 0
    shown = capsys.readouterr().out
    assert "[search]" in shown and "margin = 77" in shown
    assert main(["config", "show", "--set", "search.margn=77"]) == 1
    assert "search.margn: unknown key" in capsys.readouterr().err


def test_config_is_a_preset_name_or_a_file(capsys):
    assert main(["config", "show", "--config", "p1"]) == 0
    assert 'name = "p1"' in capsys.readouterr().out
    assert main(["config", "show", "--config", str(PROJECT_ROOT / "configs" / "p1.toml")]) == 0
    assert 'name = "p1"' in capsys.readouterr().out
    assert main(["config", "show", "--config", "p9"]) == 1
    assert "config not found: p9 (a TOML file, or a preset: p1, udacity)" in capsys.readouterr().err


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out == f"lanetrack {version('lanetrack')}\n"


@pytest.mark.parametrize("argv", [["process", "--frames", "-3"], ["process", "--threads", "0"], ["synth", "nosuch"],
                                  ["setup", str(SAMPLE)], ["bench", "--repeat", "0"], ["nosuch"]])
def test_a_usage_error_is_one_line(argv, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    prog = " ".join(["lanetrack", *argv[:1]]) if argv != ["nosuch"] else "lanetrack"
    assert exit_.value.code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"{prog}: error: ") and err.endswith(f"(see {prog} --help)\n"), err


def test_bench_checks_its_input_before_it_starts(tmp_path, capsys):
    assert main(["bench", str(tmp_path / "nope.mp4")]) == 1
    assert capsys.readouterr().err == f"lanetrack bench: error: input not found: {tmp_path / 'nope.mp4'}\n"


def test_two_runs_of_the_same_input_and_settings_give_the_same_mp4_bytes(tmp_path):
    outputs = [tmp_path / "first.mp4", tmp_path / "second.mp4"]
    for output in outputs:
        assert main(["process", "--frames", "15", "-o", str(output), "--quiet"]) == 0
    assert outputs[0].read_bytes() == outputs[1].read_bytes()


def test_one_of_a_thing_is_worded_in_the_singular(tmp_path, capsys):
    assert main(["process", "--frames", "1", "--no-video", "--telemetry", str(tmp_path / "t.jsonl")]) == 0
    summary = capsys.readouterr().out
    assert "1 frame, lanes found on 1 (100.0%)" in summary
    assert "0 departure warnings, 0 lane changes" in summary
    assert main(["process", "-o", str(SAMPLE), "--overwrite"]) == 1
    assert f"-o {SAMPLE} is the input: choose another file" in capsys.readouterr().err


def test_calibrate_needs_images(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "nothing"), "-o", str(tmp_path / "cam.json")]) == 1
    assert "no images found" in capsys.readouterr().err
    assert not (tmp_path / "cam.json").exists()


def test_p1_preset_runs_uncalibrated(tmp_path):
    clip = require(P1 / "clips" / "solidWhiteRight.mp4")
    telemetry = tmp_path / "p1.jsonl"
    assert main(["process", str(clip), "--config", "p1", "--frames", "60",
                 "-o", str(tmp_path / "p1.mp4"), "--telemetry", str(telemetry), "--quiet"]) == 0
    records = [json.loads(line) for line in telemetry.read_text().splitlines()]
    assert sum(r["detected"] for r in records) >= 55
    widths = [r["lane_width_m"] for r in records if r["detected"]]
    assert 3.0 < sorted(widths)[len(widths) // 2] < 4.4


def test_tusimple_predictions_match_the_telemetry(tmp_path):
    predictions, telemetry = tmp_path / "pred.json", tmp_path / "t.jsonl"
    assert main(["process", "--frames", "3", "--no-video", "--tusimple", str(predictions), "--telemetry",
                 str(telemetry), "--quiet"]) == 0
    lines = [json.loads(line) for line in predictions.read_text().splitlines()]
    records = [json.loads(line) for line in telemetry.read_text().splitlines()]
    assert [line["raw_file"] for line in lines] == ["sample.mp4#0", "sample.mp4#1", "sample.mp4#2"]
    for line, record in zip(lines, records, strict=True):
        assert set(line) == {"lanes", "h_samples", "raw_file", "run_time"} and line["run_time"] > 0
        assert line["h_samples"] == record["rows"]
        assert line["lanes"] == [[-2 if x is None else round(x, 1) for x in record[side]]
                                 for side in ("left_x", "right_x")]

"""`lanetrack batch`: input expansion and layout, the local pool and a real local Ray on small
generated videos, failures isolated to their rows (stops and faults: test_batch_faults)."""

from __future__ import annotations

import csv
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest
from lanetrack_cli.cli import main

from lanetrack.batch.inputs import BatchInputError, expand_inputs
from lanetrack.batch.summary import claim_batch
from lanetrack.batch.task import VideoStats, event_kind
from lanetrack.frame import RECORD_FIELDS, FrameRecord
from lanetrack.io.video import FrameReader, VideoInfo, VideoSink, probe
from lanetrack.outputs.telemetry import read_records
from tests.support.batches import render_small, summary_rows
from tests.support.paths import PROJECT_ROOT

GOOD = ("fleet/car1/front.mp4", "fleet/car2/front.mp4", "fleet/car2/rear.mp4")


@pytest.fixture(scope="module")
def videos(tmp_path_factory) -> Path:
    """Three good clips in nested folders, and the three bad kinds beside them."""
    root = tmp_path_factory.mktemp("inputs")
    for seed, name in enumerate(GOOD):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        render_small(root / name, seed)
    bad = root / "bad"
    bad.mkdir()
    (bad / "corrupt.mp4").write_bytes(np.random.default_rng(0).integers(0, 256, 20_000, np.uint8).tobytes())
    # a valid MP4 with a video stream and no frames in it
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-f", "lavfi", "-i", "color=size=160x90",
                    "-frames:v", "0", "-c:v", "libx264", str(bad / "zero.mp4")], check=True)
    with VideoSink(bad / "square.mp4", VideoInfo(96, 96, 25.0, 5)) as sink:  # 1:1, the preset is 16:9
        for value in range(5):
            sink.write(np.full((96, 96, 3), 40 * value, np.uint8))
    return root


def _batch(*args: object) -> int:
    return main(["batch", *map(str, args)])


def _without_timings(path: Path) -> list[dict]:
    """A telemetry file without what the clock measures (stage times, latency)."""
    return [{k: v for k, v in record.items() if k not in ("timings_ms", "latency_ms")} for record in read_records(path)]


def test_inputs_keep_their_relative_paths(videos, tmp_path, monkeypatch):
    monkeypatch.chdir(videos)
    (tmp_path / "list.txt").write_text(f"# a comment\n{videos / GOOD[0]}\n\n")
    listed = expand_inputs([f"@{tmp_path / 'list.txt'}"])
    assert [(v.path, v.relative) for v in listed] == [(videos / GOOD[0], Path("front.mp4"))]

    folder = expand_inputs(["fleet"])
    assert [v.relative.as_posix() for v in folder] == ["car1/front.mp4", "car2/front.mp4", "car2/rear.mp4"]
    globbed = expand_inputs(["fleet/*/front.mp4", "fleet/car2/rear.mp4", "fleet"])  # each video once
    assert [v.relative.as_posix() for v in globbed] == ["car1/front.mp4", "car2/front.mp4", "rear.mp4"]
    # the output folder inside an input folder is not searched (a second run would find its MP4s)
    assert [v.relative.as_posix() for v in expand_inputs(["fleet"], outdir="fleet/car2")] == ["car1/front.mp4"]

    with pytest.raises(BatchInputError, match="would write the same outputs"):
        expand_inputs(["fleet/car1", "fleet/car2"])  # two front.mp4 at the top of OUTDIR
    with pytest.raises(BatchInputError, match="input not found: nope.mp4"):
        expand_inputs(["nope.mp4"])
    with pytest.raises(BatchInputError, match="no videos match"):
        expand_inputs(["fleet/*.avi"])


def _record(offset_m: float | None, lane_width_m: float | None, curvature_1pm: float | None,
            events: tuple[str, ...]) -> FrameRecord:
    """A record with these values and None in the fields the figures do not read."""
    return FrameRecord(**{**dict.fromkeys(RECORD_FIELDS), "offset_m": offset_m, "lane_width_m": lane_width_m,
                          "curvature_1pm": curvature_1pm, "events": events})


def test_stats_fold_the_telemetry():
    stats = VideoStats()
    stats.add(_record(-0.2, 3.6, 0.001, ("left measurement rejected: far from prediction (d2=31)",)))
    stats.add(_record(0.1, 3.8, -0.002, ("right line lost", "right measurement rejected: scattered pixels (residual 9 px)")))
    stats.add(_record(None, None, None, ("lane lost: search restarted",)))
    figures = stats.figures()
    assert figures["offset_abs_mean_m"] == pytest.approx(0.15)
    assert figures["offset_abs_p95_m"] == pytest.approx(0.195)
    assert figures["lane_width_median_m"] == pytest.approx(3.7)
    assert (figures["curvature_min_1pm"], figures["curvature_max_1pm"]) == (-0.002, 0.001)
    assert figures["events"] == {"measurement rejected": 2, "line lost": 1, "lane lost": 1}
    assert figures["events_total"] == 4
    assert event_kind("left line recovered") == "line recovered"


@pytest.fixture(scope="module")
def local_batch(videos, tmp_path_factory) -> tuple[Path, int, str]:
    """The whole input folder through the local pool: OUTDIR, exit status, stderr."""
    outdir = tmp_path_factory.mktemp("local") / "out"
    result = subprocess.run([sys.executable, "-m", "lanetrack_cli", "batch", str(videos), "-o", str(outdir),
                             "--workers", "2"], check=False, cwd=PROJECT_ROOT, capture_output=True, text=True)
    return outdir, result.returncode, result.stderr


@pytest.mark.slow
def test_failures_are_rows_and_good_outputs_complete(videos, local_batch, capsys):
    outdir, status, err = local_batch
    assert status == 1
    rows = summary_rows(outdir)
    assert {name for name, row in rows.items() if row["status"] == "done"} == set(GOOD)
    failed = {name: row["error"] for name, row in rows.items() if row["status"] == "failed"}
    assert set(failed) == {"bad/corrupt.mp4", "bad/zero.mp4", "bad/square.mp4"}
    assert "aspect ratio" in failed["bad/square.mp4"]
    assert "cannot read video" in failed["bad/corrupt.mp4"] and "zero.mp4" in failed["bad/zero.mp4"]
    assert all(reason and "\n" not in reason for reason in failed.values())
    for name in GOOD:
        row, stem = rows[name], outdir / Path(name).with_suffix("")
        assert probe(f"{stem}_lanes.mp4").frame_count == row["frames"] == probe(videos / name).frame_count
        records = read_records(f"{stem}.jsonl")
        assert len(records) == row["frames"]
        assert row["measured_frames"] == sum(r["source"] in ("sliding_window", "look_ahead") for r in records)
        assert json.loads(Path(f"{stem}.summary.json").read_text())["status"] == "done"
        assert (row["output"], row["telemetry"]) == (f"{stem}_lanes.mp4", f"{stem}.jsonl")  # the files written
    for name in failed:  # a failed video has its summary and no other output
        stem = outdir / Path(name).with_suffix("")
        assert json.loads(Path(f"{stem}.summary.json").read_text())["status"] == "failed"
        assert not Path(f"{stem}_lanes.mp4").exists() and not Path(f"{stem}.jsonl").exists()
        assert rows[name]["output"] is None and rows[name]["telemetry"] is None
    batch = json.loads((outdir / "summary.json").read_text())["batch"]
    assert (batch["done"], batch["failed"], batch["frames"]) == (3, 3, sum(rows[name]["frames"] for name in GOOD))
    assert batch["core_hours_per_video_hour"] > 0 and batch["processing_fps"] > 0
    assert batch["cpu_ms_per_frame"] == pytest.approx(1e3 * sum(rows[name]["cpu_s"] for name in GOOD) / batch["frames"],
                                                      abs=0.01)
    for name in GOOD:  # per video: its CPU, the decoder and encoder included, over its frames and its playing time
        row = rows[name]
        assert row["cpu_ms_per_frame"] == pytest.approx(1e3 * row["cpu_s"] / row["frames"], rel=0.01)
        assert row["core_hours_per_video_hour"] == pytest.approx(row["cpu_s"] / row["duration_s"], rel=0.01)
    csv_lines = (outdir / "summary.csv").read_text().splitlines()
    assert csv_lines[0].startswith("input,name,output,telemetry,status,error,warning,frames,measured_frames")
    assert len(csv_lines) == 1 + len(rows)
    assert "failed  bad/square.mp4: video is 96x96" in err and "done    fleet/car1/front.mp4" in err

    # run again, quiet: the done ones are skipped, the failed ones tried again, and said why
    assert _batch(videos, "-o", outdir, "--quiet") == 1
    err = capsys.readouterr().err
    assert "failed  bad/square.mp4: video is 96x96" in err and "done " not in err and "skipping" not in err
    statuses = {name: row["status"] for name, row in summary_rows(outdir).items()}
    assert statuses == {**dict.fromkeys(GOOD, "skipped"), **dict.fromkeys(failed, "failed")}


def test_a_one_thread_decoder_gives_the_same_frames(udacity_clip):
    # the batch decodes each video on one thread, `process` on all cores: the frames must not differ
    default, single = FrameReader(udacity_clip, limit=30), FrameReader(udacity_clip, limit=30, threads=1)
    pairs = list(zip(default, single, strict=True))
    assert len(pairs) == 30 and all(np.array_equal(a, b) for a, b in pairs)
    assert default.loss_report() is None and single.loss_report() is None


@pytest.mark.slow
def test_a_preset_that_may_not_fit_is_said_per_video_and_at_the_end(videos, udacity_clip, tmp_path, capsys):
    inputs = tmp_path / "in"
    inputs.mkdir()
    (inputs / "real.mp4").symlink_to(udacity_clip)  # the preset's own camera and size: no warning
    (inputs / "small.mp4").symlink_to(videos / GOOD[0])  # 160x90: the 1280x720 calibration scaled onto it
    with VideoSink(inputs / "blank.mp4", VideoInfo(1280, 720, 25.0)) as sink:  # no lane to measure
        for _ in range(8):
            sink.write(np.full((720, 1280, 3), 90, np.uint8))
    outdir = tmp_path / "out"
    assert _batch(inputs, "-o", outdir, "--no-video", "--frames", "8") == 0
    err = capsys.readouterr().err
    rows = summary_rows(outdir)
    assert rows["real.mp4"]["fit_warnings"] is None
    assert rows["blank.mp4"]["fit_warnings"] == [
        "lanes measured on only 0 of 8 frames (0%): the preset 'udacity' may not fit this camera; make a preset"
        f" from this video with: lanetrack setup {inputs / 'blank.mp4'} -o my_camera.toml"]
    [scaled] = rows["small.mp4"]["fit_warnings"]
    assert scaled.startswith("the calibration udacity_camera.json is for 1280x720 frames and was scaled onto this"
                             " 160x90 video")
    for name in rows:  # the same in the video's own summary and its CSV row
        summary = json.loads((outdir / Path(name).with_suffix(".summary.json")).read_text())
        assert summary["fit_warnings"] == rows[name]["fit_warnings"]
    with (outdir / "summary.csv").open() as table:
        cells = {row["name"]: row["fit_warnings"] for row in csv.DictReader(table)}
    assert cells == {"real.mp4": "", "blank.mp4": rows["blank.mp4"]["fit_warnings"][0], "small.mp4": scaled}
    assert "done    real.mp4: 8 frames" in err and "done    blank.mp4: 8 frames (0 measured" in err
    [real_line] = [line for line in err.splitlines() if line.startswith("done    real.mp4")]
    assert "warning" not in real_line
    assert f"warning: {scaled}" in err
    assert ("lanetrack batch: warning: the preset 'udacity' may not fit 2 of the 3 videos" in err
            and err.rstrip().endswith("lanetrack setup VIDEO -o my_camera.toml"))
    assert json.loads((outdir / "summary.json").read_text())["batch"]["fit_warnings"] == 2


@pytest.mark.slow
def test_ray_runs_the_same_task(videos, local_batch, tmp_path):
    ray = pytest.importorskip("ray")
    local, on_ray = local_batch[0] / "fleet", tmp_path / "ray"
    fleet = videos / "fleet"
    ray.init(num_cpus=2, include_dashboard=False, object_store_memory=100 * 2**20)
    try:
        assert _batch(fleet, "-o", on_ray, "--no-video", "--ray") == 0
    finally:
        ray.shutdown()
    summary = json.loads((on_ray / "summary.json").read_text())
    assert summary["batch"]["runner"] == "ray local" and summary["batch"]["done"] == 3
    for name in ("car1/front", "car2/front", "car2/rear"):
        assert _without_timings(on_ray / f"{name}.jsonl") == _without_timings(local / f"{name}.jsonl")
        assert not (on_ray / f"{name}_lanes.mp4").exists()


def test_ray_missing_is_one_line(videos, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # what `import ray` meets when Ray is not installed
    assert _batch(videos / "fleet", "-o", tmp_path / "out", "--ray") == 1
    assert capsys.readouterr().err == "lanetrack batch: error: --ray needs Ray: pip install 'lanetrack[ray]'\n"
    assert not (tmp_path / "out").exists()


def test_an_input_taken_for_a_ray_address_is_one_line(videos, tmp_path, capsys):
    assert _batch("--ray", videos / "fleet", videos / "bad", "-o", tmp_path / "out") == 1
    assert capsys.readouterr().err.startswith(f"lanetrack batch: error: --ray {videos / 'fleet'}: not a Ray address")


@pytest.mark.slow  # the CLI in a subprocess: a hang must end in its timeout, not hold the suite
def test_a_ray_address_nothing_listens_at_is_one_line(videos, tmp_path):
    with socket.socket() as probe_socket:  # a port just free on loopback: nothing listens there
        probe_socket.bind(("127.0.0.1", 0))
        port = probe_socket.getsockname()[1]
    command = [sys.executable, "-m", "lanetrack_cli", "batch", str(videos / "fleet"), "-o", str(tmp_path / "out"),
               "--ray", f"127.0.0.1:{port}"]
    # without the check, Ray retries its connection for minutes: the timeout would fail the test
    done = subprocess.run(command, cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 1
    assert done.stderr == (f"lanetrack batch: error: cannot reach Ray at 127.0.0.1:{port}: nothing listens at"
                           f" 127.0.0.1:{port} (connection refused)\n")
    assert not list((tmp_path / "out").glob("**/*.jsonl"))


def test_a_second_batch_on_the_same_folder_is_refused(videos, tmp_path, capsys):
    outdir = tmp_path / "out"
    claim = claim_batch(outdir)  # a batch already running on it
    try:
        assert _batch(videos / "fleet", "-o", outdir) == 1
    finally:
        claim.release()
    assert f"another run (pid {os.getpid()}) is writing {outdir / 'summary.json'}" in capsys.readouterr().err
    assert not list(outdir.glob("**/*.jsonl"))

"""`lanetrack batch` stopped or losing part of itself, the batch as a subprocess on a real local
Ray or the local pool: SIGTERM (the finished videos kept, the same command finishes the rest), a
Ray worker killed part-way through a video (Ray runs it again; one killed more often than that is
a failed row), the Ray node lost (a row for every input, the same command finishes the rest).
Each signal lands at a point the test waits for: a video finished, or a video part-way."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import pytest

from lanetrack.outputs.telemetry import read_records
from lanetrack.io.video import probe
from tests.support.batches import descendants, render_small, summary_rows, wait_until
from tests.support.paths import PROJECT_ROOT

CLIPS = [f"clip{i}.mp4" for i in range(3)]
CLIP_S = 4.0  # 100 frames: a video part-way (RECORDS written) is far from its end
RECORDS = 12  # records in a video's temporary telemetry: it is part-way


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("in")
    for seed, name in enumerate(CLIPS):
        render_small(folder / name, seed, duration_s=CLIP_S)
    return folder


def _command(inputs: Path, outdir: Path, *options: str) -> list[str]:
    return [sys.executable, "-m", "lanetrack_cli", "batch", str(inputs), "-o", str(outdir), "--workers", "1",
            "--no-video", "--quiet", *options]


def _start(command: list[str]) -> subprocess.Popen:
    return subprocess.Popen(command, cwd=PROJECT_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _part_way(batch: subprocess.Popen, outdir: Path) -> tuple[str, int]:
    """Once a video is part-way (the temporary telemetry of a live writer, named with its pid,
    holds RECORDS records; a killed writer's stays behind): that video's input name and the pid
    of the process writing it."""

    def found() -> tuple[str, int] | None:
        assert batch.poll() is None, f"the batch ended first: {batch.communicate()[1]}"
        for path in outdir.glob(".*.tmp.jsonl"):  # .<stem>.<pid>.tmp.jsonl
            _, stem, pid, *_ = path.name.split(".")
            try:
                if psutil.pid_exists(int(pid)) and path.read_bytes().count(b"\n") >= RECORDS:
                    return f"{stem}.mp4", int(pid)
            except FileNotFoundError:  # it was just renamed: that video is finished
                continue
        return None

    return wait_until(found, "a video part-way")  # type: ignore[return-value]


def _finished(outdir: Path, name: str) -> bool:
    return (outdir / Path(name).with_suffix(".summary.json")).exists()


def _console_is_lanetrack_only(err: str) -> None:
    """Nothing of Ray's on stderr: only lanetrack's own one-line messages (no trace), its errors and
    warnings and the line of each failed video (which --quiet shows too)."""
    assert "Traceback" not in err
    assert all(line.startswith(("lanetrack batch: ", "failed  ")) for line in err.splitlines()), err


def _sigterm_part_way(command: list[str], outdir: Path) -> tuple[str, str]:
    """Run the batch `command`, SIGTERM it once one video is finished and the next is part-way;
    its stdout and stderr, after checking that it exited as a SIGTERM says (143)."""
    batch = _start(command)
    wait_until(lambda: any(_finished(outdir, name) for name in CLIPS), "a video finished")
    _part_way(batch, outdir)
    os.kill(batch.pid, signal.SIGTERM)
    out, err = batch.communicate(timeout=120)
    assert batch.returncode == 143, err
    return out, err


@pytest.mark.slow
def test_sigterm_stops_a_ray_batch_as_it_stops_the_pool(inputs, tmp_path):
    pytest.importorskip("ray")
    outdir = tmp_path / "out"
    out, err = _sigterm_part_way(_command(inputs, outdir, "--ray"), outdir)
    assert "stopped by SIGTERM" in out
    _console_is_lanetrack_only(err)  # Ray's own handler ("SIGTERM received") did not run
    rows = summary_rows(outdir)
    assert rows and all(row["status"] == "done" for row in rows.values())
    assert set(rows) < set(CLIPS)


@pytest.mark.slow
def test_resume_after_sigterm(inputs, tmp_path):
    outdir = tmp_path / "out"
    command = _command(inputs, outdir)
    out, _ = _sigterm_part_way(command, outdir)
    first = summary_rows(outdir)
    assert "stopped by SIGTERM" in out and first and set(first) < set(CLIPS)
    assert all(row["status"] == "done" for row in first.values())
    unfinished = [name for name in CLIPS if name not in first]
    # A video is finished when its summary (written last) says so: one stopped before that has no
    # summary, whatever of its other outputs had already taken their names; the resume redoes it.
    assert not any(_finished(outdir, name) for name in unfinished)

    again = subprocess.run(command, check=False, cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    rows = summary_rows(outdir)
    assert {name: row["status"] for name, row in rows.items()} == {
        **{name: "skipped" for name in CLIPS if name not in unfinished}, **dict.fromkeys(unfinished, "done")}
    assert not list(outdir.glob("*.partial.*")) and not list(outdir.glob(".*"))
    for name in CLIPS:
        assert len(read_records(outdir / Path(name).with_suffix(".jsonl"))) == probe(inputs / name).frame_count


@pytest.mark.slow
def test_a_killed_ray_worker_is_retried_and_one_killed_too_often_is_a_failed_row(inputs, tmp_path):
    pytest.importorskip("ray")
    from lanetrack.batch.ray_runner import VIDEO_RETRIES

    outdir = tmp_path / "out"
    batch = _start(_command(inputs, outdir, "--ray"))

    def kill_part_way() -> str:
        name, pid = _part_way(batch, outdir)
        [worker] = [worker for worker in descendants(batch.pid, "ray::video_task") if worker.pid == pid]
        worker.kill()
        worker.wait(timeout=30)
        return name

    retried = kill_part_way()
    wait_until(lambda: _finished(outdir, retried), f"{retried} finished on its retry")
    given_up = {kill_part_way() for _ in range(VIDEO_RETRIES + 1)}  # its first run and every retry
    out, err = batch.communicate(timeout=120)
    assert batch.returncode == 1, err
    _console_is_lanetrack_only(err)
    rows = summary_rows(outdir)
    assert set(rows) == set(CLIPS) and len(given_up) == 1 and retried not in given_up
    for name, row in rows.items():
        if name in given_up:
            assert row["status"] == "failed" and row["error"].startswith("Ray task failed: ")
            assert "\n" not in row["error"]
        else:  # the retried one too: whole, as if never killed
            assert row["status"] == "done" and row["frames"] == probe(inputs / name).frame_count
            assert len(read_records(outdir / Path(name).with_suffix(".jsonl"))) == row["frames"]
    assert "1 failed" in out


@pytest.mark.slow
def test_the_ray_node_lost_writes_every_row_and_the_same_command_finishes(inputs, tmp_path):
    pytest.importorskip("ray")
    outdir = tmp_path / "out"
    command = _command(inputs, outdir, "--ray")
    batch = _start(command)
    wait_until(lambda: any(_finished(outdir, name) for name in CLIPS), "a video finished")
    _part_way(batch, outdir)
    ray_processes = descendants(batch.pid, "")  # all the driver started: Ray's node, its workers
    [raylet] = descendants(batch.pid, "raylet")
    raylet.kill()
    out, err = batch.communicate(timeout=120)
    assert batch.returncode == 1, err
    _console_is_lanetrack_only(err)
    [error] = [line for line in err.splitlines() if line.startswith("lanetrack batch: error: ")]
    assert "Ray" in error and "the same command finishes them" in error
    log = Path(error.split("Ray's log: ")[1].split(":")[0])  # kept for the user to read; not for the test
    assert log.is_file()
    log.unlink()
    rows = summary_rows(outdir)
    assert set(rows) == set(CLIPS)
    done = {name for name, row in rows.items() if row["status"] == "done"}
    assert done and done < set(CLIPS)
    assert all(row["status"] == "failed" and "Ray" in row["error"] for name, row in rows.items() if name not in done)
    assert len((outdir / "summary.csv").read_text().splitlines()) == 1 + len(CLIPS)
    _, left = psutil.wait_procs(ray_processes, timeout=30)  # the batch's resource tracker ends just after it
    assert not left

    again = subprocess.run(command, check=False, cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert {name: row["status"] for name, row in summary_rows(outdir).items()} == {
        name: "skipped" if name in done else "done" for name in CLIPS}

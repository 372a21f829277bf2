"""The real command line driven through the failures a user meets: outputs that cannot be written
(a read-only folder, a full disk, a folder, a path used twice), runs stopped by signals (SIGTERM,
SIGHUP, a double Ctrl+C, SIGKILL then a rerun, Ctrl+C during start-up), two runs on one output,
and awkward inputs (odd sizes, audio only, truncated). Each must end in one line naming the
cause, never a traceback, and leave nothing broken or hidden behind; an interrupted run keeps a
playable partial.

Read-only folders and full disks are real tmpfs mounts (we run as root in CI); where mounting is
impossible those tests are skipped with the reason.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import imageio_ffmpeg
import pytest

from lanetrack.config import SAMPLE_TRUTH
from lanetrack.config import SAMPLE_VIDEO as SAMPLE
from lanetrack.io.video import probe
from tests.support.paths import PROJECT_ROOT, UDACITY, require
from tests.support.runs import frame_count, wait_for_encoded_frames

pytestmark = pytest.mark.slow  # every test runs the CLI in subprocesses, several under signals

FFMPEG = imageio_ffmpeg.get_ffmpeg_exe()
SMALL = "320x180"  # the sample's aspect ratio, so the preset scales to it


def lanetrack(*argv: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lanetrack_cli", *argv], capture_output=True, text=True,
                          check=False, cwd=cwd or PROJECT_ROOT, timeout=300)


def _default_hangup() -> None:
    # A suite run under `nohup` hands its children an ignored SIGHUP, which lanetrack rightly
    # leaves ignored; these runs stand for a terminal's, where a hangup ends the run.
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


def start(*argv: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "lanetrack_cli", *argv], cwd=PROJECT_ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=_default_hangup)


def one_line_error(result: subprocess.CompletedProcess, *words: str) -> str:
    """The single stderr line of a failed run, checked to name every word."""
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert all(word in lines[0] for word in words), lines[0]
    return lines[0]


def ffmpeg(*argv: str) -> None:
    subprocess.run([FFMPEG, "-v", "error", "-y", *argv], check=True, timeout=120)


def hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.fixture(scope="module")
def small_clip(tmp_path_factory) -> Path:
    """The first 40 frames of the sample at 320x180."""
    path = tmp_path_factory.mktemp("clips") / "small.mp4"
    ffmpeg("-i", str(SAMPLE), "-frames:v", "40", "-vf", f"scale={SMALL.replace('x', ':')}", str(path))
    return path


@pytest.fixture
def tmpfs(tmp_path) -> Iterator[callable]:
    """Mount tiny tmpfs folders (read-only or a few KiB) under tmp_path; unmounted afterwards."""
    mounted: list[Path] = []

    def mount(name: str, options: str) -> Path:
        folder = tmp_path / name
        folder.mkdir()
        result = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)],
                                capture_output=True, text=True, check=False)
        if result.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({result.stderr.strip() or 'not root'})")
        mounted.append(folder)
        return folder

    if os.geteuid() != 0:
        pytest.skip("mounting a read-only or full filesystem needs root")
    yield mount
    for folder in mounted:
        subprocess.run(["umount", "-l", str(folder)], check=False)


# --- outputs that cannot be written -------------------------------------------------------------

@pytest.mark.parametrize("argv", [
    ["process", "{clip}", "-o", "{ro}/o.mp4"],
    ["process", "{clip}", "-o", "{tmp}/o.mp4", "--telemetry", "{ro}/t.jsonl"],
    ["process", "{clip}", "-o", "{tmp}/o.mp4", "--tusimple", "{ro}/sub/t.json"],
    ["bench", "{clip}", "--frames", "2", "--repeat", "1", "--json", "{ro}/b.json"],
    ["synth", "-o", "{ro}/s.mp4", "--duration", "0.2", "--size", SMALL],
], ids=["process-o", "telemetry", "tusimple-subfolder", "bench-json", "synth-o"])
def test_read_only_folder_is_one_line_naming_the_file(tmpfs, tmp_path, small_clip, argv):
    ro = tmpfs("ro", "ro,size=64k")
    argv = [a.format(clip=small_clip, ro=ro, tmp=tmp_path) for a in argv]
    one_line_error(lanetrack(*argv), f"cannot write {ro}/", f"{ro} is not writable (read-only file system)")
    assert not (tmp_path / "o.mp4").exists() and hidden(tmp_path) == []


def test_calibrate_into_a_read_only_folder_fails_before_calibrating(tmpfs):
    ro = tmpfs("ro", "ro,size=64k")
    images = require(UDACITY / "camera_cal")
    one_line_error(lanetrack("calibrate", str(images), "-o", str(ro / "cam.json")), "read-only file system")


def test_full_disk_names_the_file_and_the_reason(tmpfs, tmp_path, small_clip):
    full = tmpfs("full", "size=16k")
    line = one_line_error(lanetrack("process", str(small_clip), "-o", str(full / "o.mp4"), "--quiet"),
                          str(full / "o.mp4"), "No space left on device")
    assert "Broken pipe" not in line
    assert os.listdir(full) == []
    (full / "filler").write_bytes(b"x" * 12 * 1024)  # the telemetry's first buffered lines still fit
    one_line_error(lanetrack("process", str(small_clip), "-o", str(tmp_path / "o.mp4"), "--quiet",
                             "--telemetry", str(full / "t.jsonl")), str(full / "t.jsonl"), "No space left on device")
    assert os.listdir(full) == ["filler"] and os.listdir(tmp_path) == ["full"]


def test_output_folder_same_paths_and_bad_extension_are_refused_up_front(tmp_path, small_clip):
    one_line_error(lanetrack("process", str(small_clip), "-o", str(tmp_path)), "output is a folder")
    out = tmp_path / "o.mp4"
    one_line_error(lanetrack("process", str(small_clip), "-o", str(out), "--telemetry", str(out)),
                   "--telemetry and -o are the same file")
    one_line_error(lanetrack("process", str(small_clip), "-o", str(small_clip), "--overwrite"), "is the input")
    one_line_error(lanetrack("process", str(small_clip), "-o", str(tmp_path / "o.webm")), "use one of .mp4")
    one_line_error(lanetrack("synth", "-o", str(out), "--truth", str(out)), "the same file")
    assert os.listdir(tmp_path) == []


def test_frames_must_be_at_least_one(tmp_path, small_clip):
    for bad in ("0", "-1"):
        result = lanetrack("process", str(small_clip), "-o", str(tmp_path / "o.mp4"), "--frames", bad)
        assert result.returncode == 2 and "--frames: must be a whole number of at least 1" in result.stderr
    assert os.listdir(tmp_path) == []


# --- awkward inputs -----------------------------------------------------------------------------

def test_odd_sized_video_is_padded_for_the_encoder_and_telemetry_keeps_input_pixels(tmp_path):
    source = tmp_path / "odd.mp4"
    ffmpeg("-i", str(SAMPLE), "-frames:v", "8", "-vf", "scale=641:361", "-pix_fmt", "yuv444p", str(source))
    out, telemetry = tmp_path / "o.mp4", tmp_path / "t.jsonl"
    result = lanetrack("process", str(source), "-o", str(out), "--telemetry", str(telemetry), "--quiet")
    assert result.returncode == 0, result.stderr
    info = probe(out)
    assert (info.width, info.height) == (642, 362) and frame_count(out) == 8
    records = [json.loads(line) for line in telemetry.read_text().splitlines()]
    assert len(records) == 8 and all(r["detected"] for r in records)
    assert max(r["rows"][-1] for r in records) <= 360  # rows of the 361-row input, not of the padded frame
    xs = [x for r in records for x in r["left_x"] + r["right_x"] if x is not None]
    assert 0 < min(xs) and max(xs) < 641


def test_stdin_from_a_file_or_a_pipe_reads_every_frame(tmp_path, small_clip):
    # an MP4 has its index at the end, as ffmpeg writes one by default
    faststart = tmp_path / "faststart.mp4"
    ffmpeg("-i", str(small_clip), "-c", "copy", "-movflags", "+faststart", str(faststart))
    command = [sys.executable, "-m", "lanetrack_cli", "process", "-", "--no-video", "--telemetry"]

    def frames_of(telemetry: Path) -> list[int]:
        return [json.loads(line)["frame"] for line in telemetry.read_text().splitlines()]

    with small_clip.open("rb") as redirected:  # `< small.mp4`: read as the file, index at the end or not
        run = subprocess.run([*command, str(tmp_path / "file.jsonl")], stdin=redirected, cwd=PROJECT_ROOT,
                             capture_output=True, text=True, timeout=300, check=False)
    assert run.returncode == 0 and frames_of(tmp_path / "file.jsonl") == list(range(40)), run.stderr
    piped = subprocess.run([*command, str(tmp_path / "pipe.jsonl")], input=faststart.read_bytes(), cwd=PROJECT_ROOT,
                           capture_output=True, timeout=300, check=False)
    assert piped.returncode == 0 and frames_of(tmp_path / "pipe.jsonl") == list(range(40))  # not real time
    at_end = tmp_path / "at_end.mp4"  # large enough that ffmpeg cannot hold it all while it looks for the index
    ffmpeg("-i", str(SAMPLE), "-c", "copy", str(at_end))
    unreadable = subprocess.run([*command, str(tmp_path / "moov.jsonl")], input=at_end.read_bytes(),
                                cwd=PROJECT_ROOT, capture_output=True, timeout=300, check=False)
    err = unreadable.stderr.decode()
    assert unreadable.returncode == 1 and err.count("\n") == 1 and "-movflags +faststart" in err, err


def test_audio_only_and_truncated_inputs_say_what_is_wrong(tmp_path):
    audio = tmp_path / "audio.m4a"
    ffmpeg("-f", "lavfi", "-i", "sine=duration=0.5", str(audio))
    one_line_error(lanetrack("process", str(audio), "-o", str(tmp_path / "o.mp4")), "has no video stream (audio only)")
    unfinished = tmp_path / "unfinished.mp4"
    unfinished.write_bytes(SAMPLE.read_bytes()[:50_000])  # the index (moov) is at the end: gone
    one_line_error(lanetrack("process", str(unfinished), "-o", str(tmp_path / "o.mp4")), "moov atom not found")
    assert sorted(os.listdir(tmp_path)) == ["audio.m4a", "unfinished.mp4"]


def test_lossy_input_is_reported_at_the_end(tmp_path):
    whole = tmp_path / "whole.mp4"
    ffmpeg("-i", str(SAMPLE), "-frames:v", "75", "-c", "copy", "-movflags", "+faststart", str(whole))
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 3])  # index first: the rest decodes
    result = lanetrack("process", str(cut), "-o", str(tmp_path / "o.mp4"), "--quiet")
    assert result.returncode == 0, result.stderr
    decoded = frame_count(tmp_path / "o.mp4")
    assert 0 < decoded < 70
    assert f"warning: {cut}: decoded {decoded} of the 75 frames its container lists" in result.stderr
    assert "decoder error" in result.stderr and "Traceback" not in result.stderr


# --- signals and concurrent runs ----------------------------------------------------------------

def encoders_of(path_part: str) -> list[int]:
    """Live ffmpeg processes whose command line names `path_part`."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            cmdline = (entry / "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if entry.name.isdigit() and "ffmpeg" in cmdline and path_part in cmdline:
            found.append(int(entry.name))
    return found


def kept_frames(stderr: str) -> int:
    return int(stderr.split(": ")[-1].split(" frames kept in ")[0])


@pytest.mark.parametrize("signum, status, said", [
    (signal.SIGTERM, 143, "stopped by SIGTERM"),
    (signal.SIGHUP, 129, "stopped by SIGHUP"),
])
def test_stop_signals_keep_a_playable_partial(tmp_path, signum, status, said):
    out, telemetry = tmp_path / "run.mp4", tmp_path / "run.jsonl"
    process = start("process", str(SAMPLE), "-o", str(out), "--telemetry", str(telemetry), "--quiet")
    wait_for_encoded_frames(out, process)
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == status, stderr
    assert stderr.strip().splitlines() == [stderr.strip()] and said in stderr and "Traceback" not in stderr
    frames = kept_frames(stderr)
    partial = tmp_path / "run.partial.mp4"
    assert 0 < frames < 250 and frame_count(partial) == frames
    assert len((tmp_path / "run.partial.jsonl").read_text().splitlines()) == frames
    assert sorted(os.listdir(tmp_path)) == ["run.partial.jsonl", "run.partial.mp4"]
    assert encoders_of(str(tmp_path)) == []


def test_double_ctrl_c_still_finishes_the_partial(tmp_path):
    out = tmp_path / "run.mp4"
    process = start("process", str(SAMPLE), "-o", str(out), "--quiet")
    wait_for_encoded_frames(out, process)
    process.send_signal(signal.SIGINT)
    time.sleep(0.05)  # while the encoder finishes the file
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted: " in stderr
    frames = kept_frames(stderr)
    assert 0 < frames < 250 and frame_count(tmp_path / "run.partial.mp4") == frames
    assert os.listdir(tmp_path) == ["run.partial.mp4"] and encoders_of(str(tmp_path)) == []


def test_second_run_on_the_same_output_is_refused_and_a_killed_run_is_cleaned_up(tmp_path, small_clip):
    out = tmp_path / "run.mp4"
    first = start("process", str(SAMPLE), "-o", str(out), "--quiet")
    wait_for_encoded_frames(out, first)
    one_line_error(lanetrack("process", str(small_clip), "-o", str(out), "--overwrite"),
                   f"another run (pid {first.pid}) is writing {out}")
    first.kill()
    first.communicate(timeout=60)
    deadline = time.monotonic() + 30
    while encoders_of(str(tmp_path)) and time.monotonic() < deadline:  # its encoder sees the end of input
        time.sleep(0.1)
    assert encoders_of(str(tmp_path)) == []
    assert len(hidden(tmp_path)) == 2  # what SIGKILL leaves: the temporary video and the lock
    rerun = lanetrack("process", str(small_clip), "-o", str(out), "--quiet")
    assert rerun.returncode == 0, rerun.stderr
    assert f".run.{first.pid}.tmp.mp4, left by a run that was killed while writing {out}" in rerun.stderr
    assert os.listdir(tmp_path) == ["run.mp4"] and frame_count(out) == 40


def _wait_until_catching(pid: int, signum: int, timeout_s: float = 30.0) -> None:
    """Until process `pid` has a handler for `signum` (its SigCgt mask in /proc)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        status = Path(f"/proc/{pid}/status").read_text()
        caught = int(next(line for line in status.splitlines() if line.startswith("SigCgt:")).split()[1], 16)
        if caught >> (signum - 1) & 1:
            return
        time.sleep(0.005)
    raise AssertionError(f"process {pid} did not catch signal {signum} within {timeout_s} s")


def test_ctrl_c_during_start_up_is_one_line(tmp_path):
    process = start("process", str(SAMPLE), "-o", str(tmp_path / "o.mp4"), "--quiet")
    _wait_until_catching(process.pid, signal.SIGTERM)  # lanetrack's main has begun: the imports follow
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert stderr.strip() in ("lanetrack: interrupted", "lanetrack process: interrupted: nothing written"), stderr
    assert os.listdir(tmp_path) == []


# --- Rerun and eval -----------------------------------------------------------------------------

def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def listening(port: int) -> set[str]:
    """The local addresses listening on TCP `port` (from /proc/net/tcp: hex address:port)."""
    found = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, hex_port = local.split(":")
        if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
            found.add(socket.inet_ntoa(bytes.fromhex(address)[::-1]))
    return found


def test_busy_port_and_absent_viewer_are_one_line_at_start(tmp_path, small_clip):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        one_line_error(lanetrack("process", str(small_clip), "-o", str(tmp_path / "o.mp4"), "--serve",
                                 "--port", str(port)), f"port {port} (--port) is already in use on 127.0.0.1")
    absent = free_port()
    one_line_error(lanetrack("process", str(small_clip), "-o", str(tmp_path / "o.mp4"), "--connect",
                             f"rerun+http://127.0.0.1:{absent}/proxy"), "no Rerun viewer at", "Connection refused")
    assert os.listdir(tmp_path) == []


def test_serve_listens_on_loopback_only_by_default(tmp_path, small_clip):
    port, web_port = free_port(), free_port()
    process = start("process", str(small_clip), "-o", str(tmp_path / "o.mp4"), "--quiet", "--serve",
                    "--port", str(port), "--web-port", str(web_port))
    try:
        assert "Rerun web viewer: " in process.stdout.readline()
        deadline = time.monotonic() + 30
        while not listening(port) and time.monotonic() < deadline:  # the server starts as the run does
            time.sleep(0.1)
        assert listening(port) == {"127.0.0.1"}
    finally:
        process.send_signal(signal.SIGINT)
        process.communicate(timeout=60)
    assert process.returncode in (0, 130)


def test_eval_refuses_truth_and_telemetry_of_different_lengths(tmp_path):
    truth = SAMPLE_TRUTH
    short = tmp_path / "short.jsonl"
    short.write_text("".join(truth.read_text().splitlines(keepends=True)[:25]))
    one_line_error(lanetrack("eval", "--truth", str(truth), "--telemetry", str(short)),
                   "the truth has 250 frames and the telemetry 25, 25 of them in common")
    scored = lanetrack("eval", "--truth", str(truth), "--telemetry", str(short), "--common-frames")
    assert scored.returncode == 0, scored.stderr
    assert scored.stderr.strip() == ("WARNING: the truth has 250 frames and the telemetry 25, 25 of them in"
                                     " common; scoring only the 25 common frames")
    assert "frames                      25\ndetection rate              100.00%" in scored.stdout


# --- config values (the checks live in lanetrack.config) ----------------------------------------

@pytest.mark.parametrize("argv, words", [
    (["--set", "perspective.size=[0,0]"], ["--set perspective.size=[0,0]", "greater than 0"]),
    (["--set", "perspective.src=[[1,1],[1,1],[1,1],[1,1]]"], ["perspective.src", "convex quad"]),
    (["--crf", "99"], ["--crf 99", "output.crf"]),
], ids=["canvas-size-0", "degenerate-quad", "crf-blames-the-flag"])
def test_bad_config_values_are_one_line_naming_their_source(tmp_path, small_clip, argv, words):
    line = one_line_error(lanetrack("process", str(small_clip), "-o", str(tmp_path / "o.mp4"), *argv), *words)
    assert ".toml" not in line  # the flag is to blame, not the preset file
    assert os.listdir(tmp_path) == []


def test_an_empty_preset_asks_for_the_y_scale_then_runs_on_the_defaults(tmp_path, small_clip):
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    argv = ["process", str(small_clip), "-o", str(tmp_path / "o.mp4"), "--config", str(empty), "--frames", "3", "--quiet"]
    one_line_error(lanetrack(*argv), "perspective.ym_per_px must be set for an uncalibrated camera")
    result = lanetrack(*argv, "--set", "perspective.ym_per_px=0.05")
    assert result.returncode == 0, result.stderr
    assert frame_count(tmp_path / "o.mp4") == 3

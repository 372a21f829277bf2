"""`lanetrack live --serve`: the gRPC stream and the web viewer answer on loopback, and SIGINT
stops them cleanly."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
import urllib.request

import pytest

from lanetrack.config import DEFAULT_CONFIG, load_config
from lanetrack.outputs.rerun_settings import web_viewer_url
from lanetrack.synth.renderer import render_clip
from lanetrack.synth.scenarios import scenario
from tests.support.paths import PROJECT_ROOT
from tests.support.streams import free_port

pytestmark = pytest.mark.slow  # the CLI in a subprocess, serving until stopped

FRAMES = 6
STARTUP_TIMEOUT_S = 240  # the process starting Rerun's server and streaming every frame, on a busy machine too
STOP_TIMEOUT_S = 20


def answers(port: int) -> bool:
    with socket.socket() as client:
        client.settimeout(1)
        return client.connect_ex(("127.0.0.1", port)) == 0


def test_live_serve_answers_on_loopback_and_stops_cleanly(tmp_path):
    clip = tmp_path / "clip.mp4"
    scene = scenario("easy_straight", size=(1280, 720), duration_s=FRAMES / 25.0)
    render_clip(scene, load_config(DEFAULT_CONFIG), clip, tmp_path / "clip.truth.jsonl")
    grpc_port, web_port = free_port(), free_port()
    live = subprocess.Popen(
        [sys.executable, "-m", "lanetrack_cli", "live", str(clip), "--fast", "--serve",
         "--port", str(grpc_port), "--web-port", str(web_port)],
        cwd=PROJECT_ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        lines = []
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while not any("still serving" in line for line in lines) and time.monotonic() < deadline:
            line = live.stdout.readline()
            if not line:  # the process ended: its output says why
                break
            lines.append(line)
        assert any(web_viewer_url(grpc_port, web_port) in line for line in lines), lines
        assert any("still serving" in line for line in lines), lines  # every frame streamed before the stop
        assert answers(grpc_port)
        with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=5) as page:
            assert page.status == 200
        live.send_signal(signal.SIGINT)
        output, _ = live.communicate(timeout=STOP_TIMEOUT_S)
    finally:
        live.kill()
    assert live.returncode == 0, output
    assert "stopped serving" in output and f"{FRAMES} frames streamed" in output
    assert not answers(grpc_port)

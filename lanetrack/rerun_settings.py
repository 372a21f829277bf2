"""Rerun connection defaults and URLs, importable without loading rerun-sdk (which takes seconds),
so the command line can offer the options and only `lanetrack.rerun_sink` imports rerun."""

from __future__ import annotations

import urllib.parse

DEFAULT_GRPC_PORT = 9876  # Rerun's default, so `rerun` with no argument finds a spawned viewer
DEFAULT_WEB_PORT = 9090
LOOPBACK = "127.0.0.1"  # the served ports listen on all interfaces; URLs name this machine
VIEWER_MEMORY_LIMIT = "25%"  # of system RAM; past it the viewer (or the serve buffer) drops the oldest data
JPEG_QUALITY = 75


class RerunError(RuntimeError):
    """A Rerun output could not be started or written (e.g. a port in use); the message says which."""


def grpc_url(port: int) -> str:
    """Where a viewer on this machine reaches the stream (or the spawned viewer) on `port`."""
    return f"rerun+http://{LOOPBACK}:{port}/proxy"


def web_viewer_url(grpc_port: int, web_port: int) -> str:
    """The web viewer page, told where the stream is."""
    return f"http://{LOOPBACK}:{web_port}/?url={urllib.parse.quote(grpc_url(grpc_port), safe='')}"

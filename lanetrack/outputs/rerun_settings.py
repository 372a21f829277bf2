"""Rerun connection defaults and URLs, importable without loading rerun-sdk (which takes seconds),
so the command line can offer the options and only `lanetrack.outputs.rerun_sink` imports rerun."""

from __future__ import annotations

import errno
import socket
import urllib.parse

from lanetrack.errors import LanetrackError

DEFAULT_GRPC_PORT = 9876  # Rerun's default, so `rerun` with no argument finds a spawned viewer
DEFAULT_WEB_PORT = 9090
LOOPBACK = "127.0.0.1"  # where --serve listens by default (`--bind` opens it up), and what URLs name
ALL_INTERFACES = "0.0.0.0"
CONNECT_TIMEOUT_S = 2.0  # a viewer on this machine or the LAN answers well within this
VIEWER_MEMORY_LIMIT = "25%"  # of system RAM; past it the viewer (or the serve buffer) drops the oldest data
JPEG_QUALITY = 75


class RerunError(LanetrackError, RuntimeError):
    """A Rerun output could not be started or written (e.g. a port in use); the message says which."""


def grpc_url(port: int) -> str:
    """Where a viewer on this machine reaches the stream (or the spawned viewer) on `port`."""
    return f"rerun+http://{LOOPBACK}:{port}/proxy"


def web_viewer_url(grpc_port: int, web_port: int) -> str:
    """The web viewer page, told where the stream is."""
    return f"http://{LOOPBACK}:{web_port}/?url={urllib.parse.quote(grpc_url(grpc_port), safe='')}"


def check_port_free(host: str, port: int, option: str) -> None:
    """RerunError unless a server can listen on `host:port` (checked before a URL is announced:
    rerun-sdk would otherwise serve nothing there and fail only at the end)."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a port in TIME_WAIT is free
        try:
            probe.bind((host, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise RerunError(f"port {port} ({option}) is already in use on {host}: choose another with"
                                 f" {option}") from None
            raise RerunError(f"cannot listen on {host}:{port} ({option}): {exc.strerror or exc}") from None


def check_viewer_reachable(url: str) -> None:
    """RerunError unless something accepts connections where a `--connect` URL points (rerun-sdk
    would buffer the whole run and fail at its end)."""
    parts = urllib.parse.urlsplit(url)
    if not parts.scheme.startswith("rerun") or not parts.hostname:
        raise RerunError(f"not a Rerun URL: {url} (expected e.g. {grpc_url(DEFAULT_GRPC_PORT)})")
    port = parts.port or DEFAULT_GRPC_PORT
    try:
        with socket.create_connection((parts.hostname, port), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        reason = exc.strerror or str(exc) or type(exc).__name__
        raise RerunError(f"no Rerun viewer at {url} ({reason}): start one first (`rerun`), or use --serve"
                         " or --save") from None

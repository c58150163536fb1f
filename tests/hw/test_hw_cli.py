"""`aerobridge sim payload` in a subprocess, checked with `aerobridge payload status|cycle`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator

import pytest

pytestmark = pytest.mark.timeout(120)
CLI = [sys.executable, "-m", "aerobridge"]


@pytest.fixture
def sim_board_url() -> Iterator[str]:
    proc = subprocess.Popen(
        [
            *CLI,
            "sim",
            "payload",
            "--role",
            "ebs",
            "--listen",
            "0",
            "--speed",
            "5",
            "--log-level",
            "warning",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert proc.stdout is not None
    try:
        url = proc.stdout.readline().strip()  # the board prints its URL once it listens
        assert url.startswith("socket://127.0.0.1:"), url
        yield url
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_status_and_cycle_against_sim_board(sim_board_url: str) -> None:
    out = subprocess.run(
        [*CLI, "payload", "status", "--url", sim_board_url, "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["role"] == "ebs" and report["slide"] == "closed"
    assert report["slots_loaded"] == [0, 1, 2]
    cyc = subprocess.run(
        [*CLI, "payload", "cycle", "--url", sim_board_url, "--slot", "2"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert cyc.returncode == 0, cyc.stderr
    after = subprocess.run(
        [*CLI, "payload", "status", "--url", sim_board_url, "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert json.loads(after.stdout)["slots_loaded"] == [0, 1]


def test_status_of_absent_board_exits_1() -> None:
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = subprocess.run(
        [*CLI, "payload", "status", "--url", f"socket://127.0.0.1:{port}"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 1
    assert "TransportOpenError" in out.stderr


def test_unknown_fault_is_usage_error() -> None:
    out = subprocess.run(
        [*CLI, "sim", "payload", "--role", "ebs", "--fault", "gremlins"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2
    assert "unknown fault" in out.stderr

"""`aerobridge sim vehicle` as a process: streams MAVLink as instance N, stops on SIGINT."""

from __future__ import annotations

import asyncio
import signal
import socket
import sys

from pymavlink.dialects.v20 import common as mavlink

from .conftest import WAIT_S, free_udp_port


async def _cli(*args: str) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "aerobridge",
        "sim",
        "vehicle",
        *args,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
    )


async def test_cli_vehicle_streams_heartbeats_as_its_instance_and_stops_on_sigint() -> None:
    listen, target = free_udp_port(), free_udp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", target))
    sock.setblocking(False)
    proc = await _cli(
        "--instance", "3", "--listen-port", str(listen), "--target-port", str(target),
        "--gcs-port", "0", "--wind-mps", "3", "--seed", "7",
    )  # fmt: skip
    try:
        loop = asyncio.get_running_loop()
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        heartbeat = None
        while heartbeat is None:
            data = await asyncio.wait_for(loop.sock_recv(sock, 2048), WAIT_S)
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT":
                    heartbeat = msg
        assert heartbeat.get_srcSystem() == 4 and heartbeat.autopilot == 12
        proc.send_signal(signal.SIGINT)
        await asyncio.wait_for(proc.wait(), WAIT_S)
        assert proc.returncode == 0
    finally:
        sock.close()
        if proc.returncode is None:
            proc.kill()
            await proc.wait()


async def test_cli_vehicle_exits_1_when_its_port_is_taken() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("0.0.0.0", 0))
        port = taken.getsockname()[1]
        proc = await _cli("--listen-port", str(port), "--target-port", str(free_udp_port()))
        _, stderr = await asyncio.wait_for(proc.communicate(), WAIT_S)
    assert proc.returncode == 1
    assert b"cannot bind" in stderr

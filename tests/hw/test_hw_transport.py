"""SerialTransport on its own: loop:// echo, open failure, reconnect after the peer drops."""

from __future__ import annotations

import asyncio
import socket

import pytest

from aerobridge.config.payload import PayloadConfig
from aerobridge.hw.client import PayloadClient
from aerobridge.hw.errors import TransportClosed, TransportOpenError
from aerobridge.hw.transport import LinkDown, LinkUp, SerialTransport

pytestmark = pytest.mark.timeout(60)
WAIT_S = 20.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def test_loop_url_echoes_bytes_and_close_ends_receive() -> None:
    tr = SerialTransport("loop://")
    await tr.open()
    assert await tr.write(b"\x01\x02\x00")
    got = b""
    while len(got) < 3:
        item = await asyncio.wait_for(tr.receive(), WAIT_S)
        assert isinstance(item, bytes)
        got += item
    assert got == b"\x01\x02\x00"
    await tr.close()
    with pytest.raises(TransportClosed):
        await tr.receive()


async def test_open_failure_is_transport_open_error() -> None:
    with pytest.raises(TransportOpenError):
        await SerialTransport(f"socket://127.0.0.1:{free_port()}").open()
    client = PayloadClient(PayloadConfig(url=f"socket://127.0.0.1:{free_port()}"))
    with pytest.raises(TransportOpenError):
        await client.connect()


async def test_reconnects_to_a_restarted_server_and_reports_the_gap() -> None:
    conns: list[asyncio.StreamWriter] = []
    connected = asyncio.Event()

    async def on_client(_r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        conns.append(w)
        connected.set()

    server = await asyncio.start_server(on_client, "127.0.0.1", 0)
    port = int(server.sockets[0].getsockname()[1])
    tr = SerialTransport(f"socket://127.0.0.1:{port}", backoff_initial_s=0.01, backoff_max_s=0.05)
    await tr.open()
    await asyncio.wait_for(connected.wait(), WAIT_S)
    connected.clear()
    conns[-1].close()  # the cable comes out
    down = await asyncio.wait_for(tr.receive(), WAIT_S)
    assert isinstance(down, LinkDown)
    up = await asyncio.wait_for(tr.receive(), WAIT_S)
    assert isinstance(up, LinkUp) and up.gap_s >= 0.0 and tr.reconnects == 1
    await asyncio.wait_for(connected.wait(), WAIT_S)
    conns[-1].write(b"hello")
    got = b""
    while len(got) < 5:
        item = await asyncio.wait_for(tr.receive(), WAIT_S)
        assert isinstance(item, bytes)
        got += item
    assert got == b"hello"
    await tr.close()
    server.close()
    await server.wait_closed()

"""Byte transports for link frames: UDP datagrams and serial (telemetry radio) streams.

Both carry the same MAVLink 2 frames. UDP keeps datagram boundaries (``datagram = True``: the
decoder parses each one on its own); serial is a byte stream (resynchronised on the MAVLink magic).

URLs: ``udp://BIND_HOST:BIND_PORT`` (port 0 picks a free one) and ``serial:DEVICE`` where DEVICE
is a path or any pyserial URL (``loop://``, ``socket://host:port``, ``rfc2217://...``).
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from typing import Protocol
from urllib.parse import urlsplit

import serial

from aerobridge.link.errors import TransportError

Address = tuple[str, int]
_RX_QUEUE = 256


def parse_host_port(text: str) -> Address:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise TransportError(f"{text!r}: expected HOST:PORT")
    return host.strip("[]"), int(port)


class Transport(Protocol):
    datagram: bool

    async def open(self) -> None: ...

    async def recv(self) -> tuple[bytes, Address | None]:
        """The next datagram or chunk of bytes, with its source address (UDP only)."""
        ...

    async def send(self, data: bytes, addr: Address | None = None) -> None:
        """Send to ``addr``, else the configured peer; TransportError if there is neither."""
        ...

    async def close(self) -> None: ...


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, queue: asyncio.Queue[tuple[bytes, Address | None]]) -> None:
        self.queue = queue
        self.dropped = 0

    def datagram_received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        if self.queue.full():
            # The newest data matters most on a control link: drop the oldest.
            self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait((data, (str(addr[0]), int(str(addr[1])))))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable when the peer is not up yet: not fatal for a radio-like link.
        pass


class UdpTransport:
    datagram = True

    def __init__(self, bind: Address, peer: Address | None = None, broadcast: bool = False) -> None:
        self.bind = bind
        self.peer = peer
        self.broadcast = broadcast
        self._queue: asyncio.Queue[tuple[bytes, Address | None]] = asyncio.Queue(_RX_QUEUE)
        self._transport: asyncio.DatagramTransport | None = None
        self._protocol: _UdpProtocol | None = None

    @property
    def local_address(self) -> Address:
        if self._transport is None:
            raise TransportError("UDP transport is not open")
        host, port = self._transport.get_extra_info("sockname")[:2]
        return str(host), int(port)

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if self.broadcast:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
            sock.bind(self.bind)
            sock.setblocking(False)
        except OSError as err:
            sock.close()
            raise TransportError(f"udp bind {self.bind}: {err.strerror or err}") from err
        self._transport, self._protocol = await loop.create_datagram_endpoint(
            lambda: _UdpProtocol(self._queue), sock=sock
        )

    async def recv(self) -> tuple[bytes, Address | None]:
        return await self._queue.get()

    async def send(self, data: bytes, addr: Address | None = None) -> None:
        if self._transport is None:
            raise TransportError("UDP transport is not open")
        dest = addr or self.peer
        if dest is None:
            raise TransportError("no destination: no peer_address and nothing heard yet")
        self._transport.sendto(data, dest)

    async def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None


class SerialTransport:
    """A pyserial port (``serial_for_url``) read and written from worker threads."""

    datagram = False

    def __init__(self, url: str, baud: int = 57600) -> None:
        self.url = url
        self.baud = baud
        self._port: serial.SerialBase | None = None
        self._write_lock = asyncio.Lock()

    async def open(self) -> None:
        try:
            # The read timeout bounds how long close() waits for the reader thread.
            self._port = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0.05)
        except (serial.SerialException, ValueError) as err:
            raise TransportError(f"serial {self.url}: {err}") from err

    def _read(self) -> bytes:
        port = self._port
        if port is None:
            return b""
        try:
            return bytes(port.read(max(1, port.in_waiting)))
        except (serial.SerialException, OSError, TypeError, AttributeError) as err:
            raise TransportError(f"serial {self.url}: read failed: {err}") from err

    async def recv(self) -> tuple[bytes, Address | None]:
        while True:
            if self._port is None:
                raise TransportError(f"serial {self.url}: closed")
            data = await asyncio.to_thread(self._read)
            if data:
                return data, None

    async def send(self, data: bytes, addr: Address | None = None) -> None:
        port = self._port
        if port is None:
            raise TransportError(f"serial {self.url}: not open")
        async with self._write_lock:
            try:
                await asyncio.to_thread(port.write, data)
            except (serial.SerialException, OSError) as err:
                raise TransportError(f"serial {self.url}: write failed: {err}") from err

    async def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()


def transport_from_url(
    url: str, peer_address: str | None = None, broadcast: bool = False, serial_baud: int = 57600
) -> Transport:
    """The transport a link URL names (not yet opened)."""
    if url.startswith("serial:"):
        return SerialTransport(url[len("serial:") :], serial_baud)
    parts = urlsplit(url)
    if parts.scheme != "udp" or parts.port is None:
        raise TransportError(f"{url!r}: expected udp://HOST:PORT or serial:DEVICE")
    peer = parse_host_port(peer_address) if peer_address else None
    return UdpTransport((parts.hostname or "0.0.0.0", parts.port), peer, broadcast)

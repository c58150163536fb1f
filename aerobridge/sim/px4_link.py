"""MAVLink 2 over UDP for the simulated autopilot: transport plus pymavlink framing.

Like PX4 SITL, the endpoint binds its listen port and sends to a fixed target (where MAVSDK
listens with ``udpin://``); it also answers any other peer that has sent it something recently,
so a second GCS can talk to it. ``set_up(False)`` cuts the link both ways (a fault).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from aerobridge.log import get_logger
from aerobridge.sim.vehicle_errors import SimVehicleIoError

Address = tuple[str, int]
MessageHandler = Callable[[Any, Address], None]

_PEER_TTL_S = 10.0


class _Sink:
    """The file pymavlink's ``MAVLink.send`` writes to; hands the bytes to the endpoint."""

    def __init__(self, endpoint: MavlinkUdpEndpoint) -> None:
        self._endpoint = endpoint

    def write(self, buf: bytes) -> None:
        self._endpoint.send_bytes(bytes(buf))


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, endpoint: MavlinkUdpEndpoint) -> None:
        self._endpoint = endpoint

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self._endpoint.on_datagram(data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable while nobody listens on the target yet: normal at startup.
        self._endpoint.log.debug("sim.vehicle.link.socket_error", error=str(exc))


class MavlinkUdpEndpoint:
    """One UDP socket carrying MAVLink 2 for one system id (component 1, the autopilot)."""

    def __init__(
        self,
        sysid: int,
        listen: Address,
        target: Address,
        on_message: MessageHandler,
        compid: int = 1,
        gcs: Address | None = None,
    ) -> None:
        self.sysid = sysid
        # Bound per instance (not at import), so it follows the logging configured later.
        self.log = get_logger("sim.vehicle.link")
        self.listen = listen
        self.target = target
        # PX4 SITL also streams to a GCS (QGroundControl) on UDP 14550.
        self.gcs = gcs
        self._on_message = on_message
        self.mav = mavlink.MAVLink(_Sink(self), srcSystem=sysid, srcComponent=compid)
        self._parsers: dict[Address, Any] = {}
        self._peers: dict[Address, float] = {}
        self._transport: asyncio.DatagramTransport | None = None
        self.up = True
        self.rx_count = 0
        self.tx_count = 0

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Protocol(self), local_addr=self.listen
            )
        except OSError as err:
            raise SimVehicleIoError(f"cannot bind UDP {self.listen}: {err}") from err
        self._transport = transport
        sockname = transport.get_extra_info("sockname")
        if sockname is not None:
            self.listen = (str(sockname[0]), int(sockname[1]))

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def set_up(self, up: bool) -> None:
        self.up = up

    def send(self, msg: Any) -> None:
        """Frame and send one message (sequence numbers are per endpoint, as on PX4)."""
        if not self.up or self._transport is None:
            return
        self.mav.send(msg)

    def send_bytes(self, buf: bytes) -> None:
        if self._transport is None:
            return
        self.tx_count += 1
        for addr in self._destinations():
            self._transport.sendto(buf, addr)

    def _destinations(self, exclude: Address | None = None) -> list[Address]:
        now = time.monotonic()
        out = [self.target]
        if self.gcs is not None and self.gcs not in out:
            out.append(self.gcs)
        for addr, seen in list(self._peers.items()):
            if now - seen > _PEER_TTL_S:
                del self._peers[addr]
            elif addr not in out:
                out.append(addr)
        return [a for a in out if a != exclude]

    def forward(self, buf: bytes, sender: Address) -> None:
        """Relay another system's frame unchanged to everyone but its sender (PX4 forwarding)."""
        if not self.up or self._transport is None:
            return
        for addr in self._destinations(exclude=sender):
            self._transport.sendto(buf, addr)

    def on_datagram(self, data: bytes, addr: Address) -> None:
        if not self.up:
            return
        self._peers[addr] = time.monotonic()
        parser = self._parsers.get(addr)
        if parser is None:
            parser = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
            parser.robust_parsing = True
            self._parsers[addr] = parser
        try:
            msgs = parser.parse_buffer(data) or []
        except mavlink.MAVError as err:
            self.log.debug("sim.vehicle.link.bad_frame", error=str(err), peer=addr)
            return
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                continue
            self.rx_count += 1
            self._on_message(msg, addr)

"""MAVSDK connection strings: checked before MAVSDK sees them, so a typo fails with a clear reason.

MAVSDK's own answer to a bad string is a bare ``CONNECTION_URL_INVALID`` (or ``SOCKET_ERROR`` for
``udpin://localhost:P``); this module says what is wrong and what to write instead. Pure, no I/O.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass

from aerobridge.flight.errors import InvalidConnectionUrl

_NETWORK_SCHEMES = ("udpin", "udpout", "tcpin", "tcpout")
_DEPRECATED_SCHEMES = ("udp", "tcp")
_SERIAL_SCHEMES = ("serial", "serial_flowcontrol")

EXAMPLES = (
    "udpin://0.0.0.0:14540 (listen, as for PX4 SITL)",
    "udpout://192.168.1.10:14550 (send to a host)",
    "tcpout://127.0.0.1:5760",
    "serial:///dev/ttyTHS1:921600",
)


@dataclass(frozen=True)
class ConnectionUrl:
    """A validated connection string, split into its parts."""

    url: str
    scheme: str
    host: str | None = None  # network schemes
    port: int | None = None
    device: str | None = None  # serial schemes
    baud: int | None = None

    @property
    def deprecated(self) -> bool:
        return self.scheme in _DEPRECATED_SCHEMES


def _fail(url: str, why: str) -> InvalidConnectionUrl:
    return InvalidConnectionUrl(
        f"bad MAVSDK connection string {url!r}: {why}; examples: " + ", ".join(EXAMPLES)
    )


def _port(url: str, text: str) -> int:
    if not text.isdigit():
        raise _fail(url, f"port {text!r} is not a number")
    port = int(text)
    if not 1 <= port <= 65535:
        raise _fail(url, f"port {port} is outside 1..65535")
    return port


def parse_connection_url(url: str) -> ConnectionUrl:
    """Validate ``url`` the way MAVSDK 4.1 parses it; raise ``InvalidConnectionUrl`` saying why."""
    scheme, sep, rest = url.partition("://")
    if not sep:
        raise _fail(url, "missing '<scheme>://'")
    if scheme in _SERIAL_SCHEMES:
        device, colon, baud_text = rest.rpartition(":")
        if not colon or not device:
            raise _fail(url, "serial needs a device and a baud rate, e.g. /dev/ttyUSB0:57600")
        if not device.startswith("/") and not device.upper().startswith("COM"):
            raise _fail(url, f"serial device {device!r} is not a path")
        if not baud_text.isdigit() or int(baud_text) <= 0:
            raise _fail(url, f"baud rate {baud_text!r} is not a positive number")
        return ConnectionUrl(url=url, scheme=scheme, device=device, baud=int(baud_text))
    if scheme in _NETWORK_SCHEMES or scheme in _DEPRECATED_SCHEMES:
        host, colon, port_text = rest.rpartition(":")
        if not colon:
            raise _fail(url, "missing ':<port>'")
        port = _port(url, port_text)
        if scheme in ("udpin", "tcpin"):
            # MAVSDK binds to a literal address: no hostnames, and an empty host is refused.
            if not host:
                raise _fail(url, "no local address; use 0.0.0.0 to listen on all interfaces")
            try:
                ipaddress.IPv4Address(host)
            except ValueError as err:
                raise _fail(url, f"local address {host!r} must be an IPv4 address") from err
        elif scheme in ("udpout", "tcpout") and not host:
            raise _fail(url, "no remote host")
        return ConnectionUrl(url=url, scheme=scheme, host=host or None, port=port)
    raise _fail(url, f"unknown scheme {scheme!r}")

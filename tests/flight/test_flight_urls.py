"""Connection-string validation, cross-checked against what MAVSDK itself accepts."""

from __future__ import annotations

import asyncio
import socket

import pytest

from aerobridge.flight.errors import InvalidConnectionUrl
from aerobridge.flight.urls import parse_connection_url


@pytest.mark.parametrize(
    ("url", "scheme", "host", "port"),
    [
        ("udpin://0.0.0.0:14540", "udpin", "0.0.0.0", 14540),
        ("udpout://192.168.1.10:14550", "udpout", "192.168.1.10", 14550),
        ("udpout://localhost:14550", "udpout", "localhost", 14550),
        ("tcpout://127.0.0.1:5760", "tcpout", "127.0.0.1", 5760),
        ("tcpin://0.0.0.0:5760", "tcpin", "0.0.0.0", 5760),
    ],
)
def test_network_urls(url: str, scheme: str, host: str, port: int) -> None:
    parsed = parse_connection_url(url)
    assert (parsed.scheme, parsed.host, parsed.port) == (scheme, host, port)
    assert not parsed.deprecated


def test_serial_url() -> None:
    parsed = parse_connection_url("serial:///dev/ttyTHS1:921600")
    assert (parsed.scheme, parsed.device, parsed.baud) == ("serial", "/dev/ttyTHS1", 921600)


def test_deprecated_udp_is_flagged() -> None:
    assert parse_connection_url("udp://:14540").deprecated


@pytest.mark.parametrize(
    ("url", "why"),
    [
        ("udpin://:14540", "0.0.0.0"),
        ("udpin://localhost:14540", "IPv4"),
        ("udpin://0.0.0.0", "port"),
        ("udpin://0.0.0.0:99999", "1..65535"),
        ("udpin://0.0.0.0:abc", "not a number"),
        ("udpout://:14550", "remote host"),
        ("serial:///dev/ttyUSB0", "baud"),
        ("serial://ttyUSB0:57600", "path"),
        ("bogus://x:1", "unknown scheme"),
        ("0.0.0.0:14540", "scheme"),
    ],
)
def test_bad_urls_say_why(url: str, why: str) -> None:
    with pytest.raises(InvalidConnectionUrl, match=why) as info:
        parse_connection_url(url)
    assert "udpin://0.0.0.0:14540" in str(info.value)  # shows what to write instead
    assert isinstance(info.value, ValueError)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def test_parser_agrees_with_mavsdk() -> None:
    """Strings we accept open in MAVSDK; strings we refuse, MAVSDK refuses too."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkError

    port = _free_udp_port()
    good = [f"udpin://0.0.0.0:{port}", f"udpout://127.0.0.1:{_free_udp_port()}"]
    bad = [f"udpin://:{port}", f"udpin://localhost:{port}", "udpin://0.0.0.0", "bogus://x:1"]
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    try:
        for url in good:
            parse_connection_url(url)
            await mavsdk.add_any_connection(url)
        for url in bad:
            with pytest.raises(InvalidConnectionUrl):
                parse_connection_url(url)
            with pytest.raises(MavsdkError):
                await mavsdk.add_any_connection(url)
    finally:
        await asyncio.get_running_loop().run_in_executor(None, mavsdk.destroy)

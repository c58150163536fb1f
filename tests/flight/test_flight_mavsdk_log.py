"""MAVSDK's own log lines reach the flight log when routed."""

from __future__ import annotations

from pathlib import Path

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

from aerobridge.flight.mavsdk_log import route_mavsdk_log, unroute_mavsdk_log
from aerobridge.log import configure_logging, read_flight_log


def test_mavsdk_lines_become_flight_events(tmp_path: Path) -> None:
    path = tmp_path / "log.jsonl"
    writer = configure_logging("error", flight_log=path)
    route_mavsdk_log("info")
    try:
        mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
        mavsdk.destroy()
    finally:
        unroute_mavsdk_log()
        if writer is not None:
            writer.close()
    lines = [e for e in read_flight_log(path) if e["event"] == "flight.mavsdk"]
    assert any("MAVSDK version" in e["text"] for e in lines)
    assert all(e["level"] in ("info", "warning", "error") for e in lines)

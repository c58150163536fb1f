"""MAVSDK's own log lines (connection, discovery, command retries) as structlog events.

By default libmavsdk prints coloured lines to stderr that the flight log never sees. After
``route_mavsdk_log()`` each line becomes a ``flight.mavsdk`` event (``text``, ``source``) at the
mapped level, and MAVSDK's printing stops. MAVSDK's logger is process-wide, so this is too: call
it once from the application's entry point, and ``unroute_mavsdk_log()`` to restore printing.
"""

from __future__ import annotations

from mavsdk.logging import LogLevel, log_subscribe, log_unsubscribe

from aerobridge.log import get_logger

_LEVELS = {
    LogLevel.DEBUG: "debug",
    LogLevel.INFO: "info",
    LogLevel.WARN: "warning",
    LogLevel.ERROR: "error",
}


def route_mavsdk_log(min_level: str = "info") -> None:
    """Forward MAVSDK log lines at ``min_level`` and above; drop the rest (no printing either)."""
    order = ["debug", "info", "warning", "error"]
    threshold = order.index(min_level)
    log = get_logger("flight")

    def on_line(level: LogLevel, text: str, source_file: str | None, line: int) -> bool:
        # Runs on MAVSDK's threads; structlog's writers are thread-safe.
        name = _LEVELS.get(level, "info")
        if order.index(name) >= threshold:
            source = f"{source_file}:{line}" if source_file else None
            getattr(log, name)("flight.mavsdk", text=text, source=source)
        return True  # suppress MAVSDK's own printing

    log_subscribe(on_line)


def unroute_mavsdk_log() -> None:
    log_unsubscribe()

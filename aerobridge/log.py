"""Structured logging: readable console lines and a JSON-lines flight log.

Every event has a stable dotted name (``phase.entered``, ``payload.dispense.ack``) and carries
``t_mono_s`` (time.monotonic, for durations and plots) and ``t_wall`` (ISO 8601 UTC, for
correlating with other logs). The flight log is one JSON object per line; ``read_flight_log``
reads it back for the report tool and the tests.
"""

from __future__ import annotations

import json
import logging
import sys
import threading
import time
from collections.abc import Iterator, MutableMapping
from datetime import datetime, timezone
from pathlib import Path
from typing import IO, Any, TextIO

import structlog

_LEVELS = {"debug": 10, "info": 20, "warning": 30, "error": 40, "critical": 50}


def _default(obj: object) -> Any:
    # numpy scalars/arrays, Paths, enums: log them as plain JSON values.
    tolist = getattr(obj, "tolist", None)
    if callable(tolist):
        return tolist()
    value = getattr(obj, "value", None)
    if value is not None and isinstance(value, (str, int, float)):
        return value
    return str(obj)


class FlightLogWriter:
    """Appends events to a JSON-lines file; thread-safe, flushed per line so a crash loses nothing."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._fh: IO[str] = path.open("a", encoding="utf-8")
        self._lock = threading.Lock()

    def __call__(
        self, _logger: object, _method: str, event_dict: MutableMapping[str, Any]
    ) -> MutableMapping[str, Any]:
        line = json.dumps(dict(event_dict), default=_default, separators=(",", ":"))
        with self._lock:
            if not self._fh.closed:
                self._fh.write(line + "\n")
                self._fh.flush()
        return event_dict

    def close(self) -> None:
        with self._lock:
            self._fh.close()


def _add_times(
    _logger: object, _method: str, event_dict: MutableMapping[str, Any]
) -> MutableMapping[str, Any]:
    event_dict.setdefault("t_mono_s", round(time.monotonic(), 6))
    event_dict.setdefault("t_wall", datetime.now(timezone.utc).isoformat(timespec="microseconds"))
    return event_dict


class _ConsoleFilter:
    def __init__(self, level: str) -> None:
        self.min_level = _LEVELS[level]

    def __call__(
        self, _logger: object, method: str, event_dict: MutableMapping[str, Any]
    ) -> MutableMapping[str, Any]:
        if _LEVELS.get(event_dict.get("level", method), 20) < self.min_level:
            raise structlog.DropEvent
        return event_dict


class _CurrentStderr:
    """Resolves ``sys.stderr`` at each write, so a replaced stream (test runners, CliRunner) that
    is later closed never leaves the logger writing to a dead file."""

    def write(self, text: str) -> int:
        return sys.stderr.write(text)

    def flush(self) -> None:
        sys.stderr.flush()


_writer: list[FlightLogWriter] = []


def configure_logging(
    level: str = "info",
    flight_log: Path | None = None,
    console: TextIO | None = None,
    console_json: bool = False,
) -> FlightLogWriter | None:
    """Configure structlog for this process. Returns the flight-log writer, if one was asked for.

    The flight log records every event at debug and above; the console shows ``level`` and above
    on stderr (stdout stays free for machine-readable output such as ``--json``).
    """
    for old in _writer:
        old.close()
    _writer.clear()
    writer = FlightLogWriter(flight_log) if flight_log is not None else None
    if writer is not None:
        _writer.append(writer)
    processors: list[Any] = [
        structlog.contextvars.merge_contextvars,
        structlog.processors.add_log_level,
        _add_times,
        structlog.processors.format_exc_info,
    ]
    if writer is not None:
        processors.append(writer)
    processors.append(_ConsoleFilter(level))
    if console_json:
        processors.append(structlog.processors.JSONRenderer(default=_default))
    else:
        processors.append(structlog.dev.ConsoleRenderer(colors=False, sort_keys=False))
    structlog.configure(
        processors=processors,
        wrapper_class=structlog.make_filtering_bound_logger(logging.DEBUG),
        logger_factory=structlog.PrintLoggerFactory(
            file=console if console is not None else _CurrentStderr()  # type: ignore[arg-type]
        ),
        cache_logger_on_first_use=False,
    )
    return writer


def get_logger(component: str) -> Any:
    """A logger bound to a component name (``flight``, ``vision``, ``link``, ...).

    Lazy: a module-level logger created at import, before ``configure_logging`` ran, still
    follows the configuration in force when it logs (else it would print to stdout).
    """
    return structlog.get_logger(component=component)


def read_flight_log(path: Path) -> Iterator[dict[str, Any]]:
    """Yield the events of a JSON-lines flight log; a torn last line (crash) is skipped."""
    with path.open(encoding="utf-8") as fh:
        for line in fh:
            line = line.strip()
            if not line:
                continue
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(event, dict):
                yield event

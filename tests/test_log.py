from __future__ import annotations

import enum
import io
from pathlib import Path

import numpy as np
import structlog

from aerobridge.log import configure_logging, get_logger, read_flight_log


class _Mode(enum.Enum):
    HOLD = "hold"


def test_flight_log_keeps_debug_events_below_the_console_level(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    console = io.StringIO()
    writer = configure_logging("warning", flight_log=path, console=console)
    try:
        log = get_logger("flight")
        log.debug("x.debug", v=np.float64(1.5), arr=np.arange(3), mode=_Mode.HOLD, p=tmp_path)
        log.warning("x.warn")
        # Flushed per line: readable before close (a crash must lose nothing).
        events = list(read_flight_log(path))
    finally:
        assert writer is not None
        writer.close()
        structlog.reset_defaults()
    assert [e["event"] for e in events] == ["x.debug", "x.warn"]
    first = events[0]
    assert first["component"] == "flight" and first["level"] == "debug"
    assert first["v"] == 1.5 and first["arr"] == [0, 1, 2] and first["mode"] == "hold"
    assert first["p"] == str(tmp_path)
    assert isinstance(first["t_mono_s"], float) and first["t_wall"].endswith("+00:00")
    assert "x.debug" not in console.getvalue() and "x.warn" in console.getvalue()


def test_torn_last_line_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    path.write_text('{"event":"a"}\n{"event":"b"}\n{"event":"c","t_mo')
    assert [e["event"] for e in read_flight_log(path)] == ["a", "b"]

"""Logging: console level and the JSON-lines flight log."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field

from aerobridge.config.base import Section


class LogConfig(Section):
    level: Literal["debug", "info", "warning", "error"] = "info"
    flight_log_dir: Path = Field(Path("runs/logs"), description="Where flight logs are written")

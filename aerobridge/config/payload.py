"""Payload microcontroller settings (the payload issue owns this section)."""

from __future__ import annotations

from pydantic import Field

from aerobridge.config.base import Section


class PayloadConfig(Section):
    url: str = Field("socket://127.0.0.1:5700", description="pyserial URL or device path")
    baudrate: int = Field(115200, gt=0)
    slide_timeout_s: float = Field(3.0, gt=0)
    dispense_timeout_s: float = Field(3.0, gt=0)

"""Payload microcontroller settings (the payload issue owns this section)."""

from __future__ import annotations

from pydantic import Field

from aerobridge.config.base import Section


class PayloadConfig(Section):
    url: str = Field("socket://127.0.0.1:5700", description="pyserial URL or device path")
    baudrate: int = Field(115200, gt=0)
    slide_timeout_s: float = Field(3.0, gt=0, description="Deadline for one slide travel")
    dispense_timeout_s: float = Field(3.0, gt=0, description="Deadline for a battery to leave")
    response_timeout_s: float = Field(
        0.1, gt=0, description="Wait for one response before resending the request"
    )
    retries: int = Field(3, ge=0, le=10, description="Resends of a request without a response")
    heartbeat_period_s: float = Field(0.2, gt=0, description="Host heartbeat / status poll period")
    silence_timeout_s: float = Field(
        1.0, gt=0, description="No valid frame for this long: the board is silent (BoardSilent)"
    )
    board_failsafe_s: float = Field(
        2.0,
        ge=0,
        description="Board folds its slide in after this long without the host (0: disabled)",
    )
    reconnect_backoff_initial_s: float = Field(0.05, gt=0)
    reconnect_backoff_max_s: float = Field(1.0, gt=0)

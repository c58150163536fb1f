"""Drone-to-drone link settings (the link issue owns this section)."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from aerobridge.config.base import Section


class LinkConfig(Section):
    url: str = Field("udp://127.0.0.1:14600", description="Link transport URL")
    key_file: Path = Field(Path("fleet.key"), description="32-byte fleet signing key (mode 0600)")
    peer_lost_s: float = Field(3.0, gt=0)

"""The root config document: one section per subsystem."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from aerobridge.config.airframe import AirframeConfig
from aerobridge.config.base import Section
from aerobridge.config.camera import CameraConfig
from aerobridge.config.flight import FlightConfig
from aerobridge.config.link import LinkConfig
from aerobridge.config.log import LogConfig
from aerobridge.config.mission import MissionConfig
from aerobridge.config.payload import PayloadConfig
from aerobridge.config.vision import VisionConfig


class AppConfig(Section):
    """Everything one companion computer (EBS or receiver) needs."""

    version: Literal[1] = Field(1, description="Config document version")
    role: Literal["ebs", "receiver"] = "ebs"
    airframe: AirframeConfig = Field(default_factory=AirframeConfig)
    camera: CameraConfig = Field(default_factory=CameraConfig)
    flight: FlightConfig = Field(default_factory=FlightConfig)
    vision: VisionConfig = Field(default_factory=VisionConfig)
    link: LinkConfig = Field(default_factory=LinkConfig)
    payload: PayloadConfig = Field(default_factory=PayloadConfig)
    mission: MissionConfig = Field(default_factory=MissionConfig)
    log: LogConfig = Field(default_factory=LogConfig)

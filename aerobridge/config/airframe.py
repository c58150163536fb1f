"""The airframe and payload geometry of both drones (defaults: the paper's hardware)."""

from __future__ import annotations

from pydantic import Field

from aerobridge.config.base import Section


class AirframeConfig(Section):
    frame_diagonal_mm: float = Field(695.0, gt=0, description="Motor-to-motor diagonal")
    prop_diameter_in: float = Field(13.0, gt=0, description="Propeller diameter")
    mass_kg: float = Field(3.2, gt=0, description="Take-off mass with payload")
    ebs_slide_length_mm: float = Field(230.0, gt=0, description="EBS 45 deg slide length")
    receiver_slide_length_mm: float = Field(210.0, gt=0, description="Receiver slide length")
    slide_angle_deg: float = Field(45.0, gt=0, lt=90, description="Slide angle below horizontal")

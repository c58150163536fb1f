"""The EBS camera: calibration file and mount on the airframe."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from aerobridge.config.base import Section


class CameraMountConfig(Section):
    """Camera pose on the airframe (body FRD): position of the optical centre and pitch down."""

    pitch_down_deg: float = Field(45.0, ge=0, le=90, description="Optical axis below horizontal")
    yaw_deg: float = Field(0.0, ge=-180, le=180, description="Optical axis yaw from body forward")
    x_forward_m: float = Field(0.12, description="Optical centre ahead of the body origin")
    y_right_m: float = Field(0.0, description="Optical centre right of the body origin")
    z_down_m: float = Field(0.05, description="Optical centre below the body origin")


class CameraConfig(Section):
    source: str = Field(
        "sim://127.0.0.1:5601",
        description="Camera source: a V4L2 device (/dev/video0), a GStreamer pipeline, a video "
        "file, a folder of images, or sim://host:port",
    )
    calibration_file: Path | None = Field(
        None, description="OpenCV FileStorage YAML or ROS camera_info YAML; None: built-in default"
    )
    fps: float = Field(30.0, gt=0, le=240)
    mount: CameraMountConfig = Field(default_factory=CameraMountConfig)

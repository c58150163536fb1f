"""Vision error hierarchy: every foreign failure (OpenCV, YAML, socket) is converted to one of these."""

from __future__ import annotations


class VisionError(Exception):
    """Base of every vision error."""


class BoardError(VisionError):
    """A board definition file is missing, malformed or inconsistent."""


class CalibrationError(VisionError):
    """A calibration file is missing or malformed, or does not match the frames."""


class ImageError(VisionError):
    """An image is empty, corrupt, or of an unsupported type."""


class SourceError(VisionError):
    """A camera source could not be opened or read."""


class SourceClosed(SourceError):
    """The source has no more frames (end of file/folder) or was closed."""


class ConnectionLost(SourceError):
    """A network source (sim://) lost its connection."""

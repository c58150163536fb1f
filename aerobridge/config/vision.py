"""Vision pipeline settings (the vision issue owns this section)."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from aerobridge.config.base import Section


class VisionConfig(Section):
    board_file: Path | None = Field(None, description="Board YAML; None: the paper's CMP board")
    max_reprojection_error_px: float = Field(2.0, gt=0)
    marker_lost_timeout_s: float = Field(0.5, gt=0)

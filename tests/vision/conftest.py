"""Shared fixtures for the vision tests: the default board, ideal cameras, rendered frames."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import structlog

from aerobridge.vision.board import Board
from aerobridge.vision.calibration import CameraCalibration


@pytest.fixture(scope="session")
def board() -> Board:
    return Board.default()


@pytest.fixture(scope="session")
def calib() -> CameraCalibration:
    return CameraCalibration.default(640, 480)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture(autouse=True)
def _reset_logging() -> Iterator[None]:
    """CLI commands point structlog at the runner's stderr, which closes after the command."""
    yield
    structlog.reset_defaults()

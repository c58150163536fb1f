"""Each link test starts with structlog's defaults: a CLI test (here or in another area) may
have configured logging onto a stream that is closed by now."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import structlog


@pytest.fixture(autouse=True)
def _fresh_logging() -> Iterator[None]:
    structlog.reset_defaults()
    yield
    structlog.reset_defaults()

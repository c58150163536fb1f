"""The EBS's current service, kept on disk so that a restarted application knows whom it was
serving: killed in the lock, it comes back to a vehicle in the air beside a receiver it no
longer remembers. The file holds the receiver's link id, the handoff id and the receiver's
reported GPS position; it is written when a job starts and removed when the job ends.

The file is input like any other: a restart reads it as hostile (format, ranges, finiteness,
size), and a bad one is one clear line and no journal, never a crash.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from aerobridge.geometry import GeoPoint

MAX_BYTES = 4096  # a journal is a few hundred bytes: anything larger is not ours


class JournalError(Exception):
    """The journal file exists but is not a journal we can trust."""


class SortieRecord(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    format: Literal["aerobridge-ebs-sortie"] = "aerobridge-ebs-sortie"
    version: Literal[1] = 1
    receiver_id: int = Field(ge=1, le=255)
    handoff_id: int = Field(ge=1, le=2**31)
    request_id: int = Field(ge=0, le=2**32)
    lat_deg: float = Field(ge=-90.0, le=90.0)
    lon_deg: float = Field(ge=-180.0, le=180.0)
    alt_amsl_m: float = Field(ge=-1000.0, le=20000.0)

    @field_validator("lat_deg", "lon_deg", "alt_amsl_m")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("not finite")
        return v

    @property
    def receiver_position(self) -> GeoPoint:
        return GeoPoint(self.lat_deg, self.lon_deg, self.alt_amsl_m)


def journal_path(link_state_file: Path) -> Path:
    """Beside the link's state file (the same data folder, kept across restarts)."""
    return link_state_file.with_name("ebs-sortie.json")


class SortieJournal:
    def __init__(self, path: Path | None) -> None:
        """``path`` None: keep nothing (tests, a vehicle without a data folder)."""
        self.path = path

    def begin(self, record: SortieRecord) -> None:
        """Write atomically (a crash mid-write leaves the old file or the new one, whole)."""
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(record.model_dump_json(), encoding="utf-8")
        os.replace(tmp, self.path)

    def end(self) -> None:
        if self.path is not None:
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()

    def read(self) -> SortieRecord | None:
        """The journal left by the last run; None if there is none. Raises JournalError (one
        line saying what is wrong) for a file that is not a valid journal."""
        if self.path is None:
            return None
        try:
            with self.path.open("rb") as fh:
                data = fh.read(MAX_BYTES + 1)
        except FileNotFoundError:
            return None
        except OSError as err:
            raise JournalError(f"{self.path}: cannot read: {err.strerror or err}") from err
        if len(data) > MAX_BYTES:
            raise JournalError(f"{self.path}: over {MAX_BYTES} bytes, not a sortie journal")
        try:
            doc = json.loads(data.decode("utf-8"))
            return SortieRecord.model_validate(doc)
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise JournalError(f"{self.path}: not JSON ({err})") from err
        except ValidationError as err:
            first = err.errors()[0]
            where = ".".join(str(p) for p in first["loc"]) or "document"
            raise JournalError(f"{self.path}: {where}: {first['msg']}") from err

"""The EBS's sortie journal: what a restarted application trusts of the file its predecessor left."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from aerobridge.missions.ebs_journal import (
    MAX_BYTES,
    JournalError,
    SortieJournal,
    SortieRecord,
    journal_path,
)

RECORD = SortieRecord(
    receiver_id=2,
    handoff_id=7,
    request_id=123456,
    lat_deg=47.397742,
    lon_deg=8.545594,
    alt_amsl_m=493.5,
)


def test_begin_read_end(tmp_path: Path) -> None:
    j = SortieJournal(journal_path(tmp_path / "link-state.json"))
    assert j.read() is None  # nothing left by a previous run
    j.begin(RECORD)
    assert j.read() == RECORD
    assert not list(tmp_path.glob("*.tmp"))  # written by rename: never half a file
    j.begin(RECORD.model_copy(update={"handoff_id": 8}))
    got = j.read()
    assert got is not None and got.handoff_id == 8
    assert got.receiver_position.lat_deg == pytest.approx(47.397742)
    j.end()
    assert j.read() is None
    j.end()  # ending twice is harmless


def test_no_path_keeps_nothing(tmp_path: Path) -> None:
    j = SortieJournal(None)
    j.begin(RECORD)
    assert j.read() is None
    assert not list(tmp_path.iterdir())


def _doc(**changes: object) -> str:
    doc = json.loads(RECORD.model_dump_json())
    doc.update(changes)
    return json.dumps(doc)


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("", "not JSON"),
        ("{", "not JSON"),
        ("\xff\xfe", "not JSON"),
        ("[1, 2]", "document"),
        (_doc(format="something-else"), "format"),
        (_doc(version=2), "version"),
        (_doc(lat_deg=float("nan")), "lat_deg"),  # json.dumps writes NaN
        (_doc(alt_amsl_m=float("inf")), "alt_amsl_m"),
        (_doc(lat_deg=91.0), "lat_deg"),
        (_doc(receiver_id=0), "receiver_id"),
        (_doc(handoff_id=1.5), "handoff_id"),
        (_doc(extra=1), "extra"),
        ('{"receiver_id": 2}', "handoff_id"),
        (" " * (MAX_BYTES + 1), f"over {MAX_BYTES} bytes"),
    ],
)
def test_a_hostile_file_is_one_clear_line(tmp_path: Path, text: str, says: str) -> None:
    path = tmp_path / "ebs-sortie.json"
    path.write_bytes(text.encode("utf-8", "surrogateescape") if text != "\xff\xfe" else b"\xff\xfe")
    with pytest.raises(JournalError) as err:
        SortieJournal(path).read()
    line = str(err.value)
    assert "\n" not in line and str(path) in line and says in line, line


def test_an_unreadable_path_is_a_journal_error(tmp_path: Path) -> None:
    (tmp_path / "ebs-sortie.json").mkdir()  # a directory where the file should be
    with pytest.raises(JournalError, match="cannot read"):
        SortieJournal(tmp_path / "ebs-sortie.json").read()

"""``transfer_s`` is the paper's transfer: the EBS's slide opening ... closed again."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from aerobridge.report.summary import load_sources, summarize, summary_json


def _write(path: Path, events: list[dict[str, Any]]) -> Path:
    path.write_text("".join(json.dumps(e) + "\n" for e in events))
    return path


def _handoff(t0: float, slide_events: bool) -> list[dict[str, Any]]:
    events: list[dict[str, Any]] = [
        {"event": "phase.entered", "phase": "handoff", "t_mono_s": t0},
        {"event": "handoff.commit", "t_mono_s": t0 + 0.1},
    ]
    if slide_events:
        events += [
            {"event": "payload.slide.opening", "t_mono_s": t0 + 0.6},
            {"event": "payload.dispense.start", "t_mono_s": t0 + 2.2},
            {"event": "handoff.received", "t_mono_s": t0 + 3.7},
            {"event": "payload.slide.closed", "t_mono_s": t0 + 5.3},
        ]
    events.append(
        {"event": "phase.exited", "phase": "handoff", "result": "success", "t_mono_s": t0 + 5.4}
    )
    return events


def test_transfer_is_open_to_closed_from_the_ebs_log(tmp_path: Path) -> None:
    ebs = _write(tmp_path / "ebs-1.jsonl", _handoff(10.0, True))
    # The receiver opens later and closes earlier: the EBS's own span is the transfer.
    rec = _write(
        tmp_path / "receiver-1.jsonl",
        [
            {"event": "payload.slide.opening", "t_mono_s": 10.7},
            {"event": "payload.slide.closed", "t_mono_s": 15.2},
        ],
    )
    s = summarize(load_sources([rec, ebs]))
    assert s.transfer_s is not None and abs(s.transfer_s - 4.7) < 1e-9
    assert s.handoff_phase_s is not None and abs(s.handoff_phase_s - 5.4) < 1e-9
    out = summary_json(s)
    assert out["transfer_s"] == s.transfer_s and out["handoff_phase_s"] == s.handoff_phase_s


def test_transfer_falls_back_to_the_phase_without_slide_events(tmp_path: Path) -> None:
    s = summarize(load_sources([_write(tmp_path / "ebs-1.jsonl", _handoff(10.0, False))]))
    assert s.transfer_s is not None and abs(s.transfer_s - 5.4) < 1e-9


def test_an_unclosed_slide_is_no_transfer_time(tmp_path: Path) -> None:
    events = [e for e in _handoff(10.0, True) if e["event"] != "payload.slide.closed"]
    s = summarize(load_sources([_write(tmp_path / "ebs-1.jsonl", events)]))
    assert s.transfer_s == s.handoff_phase_s

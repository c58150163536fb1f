"""``aerobridge sim suite``: scenario discovery, judging a run folder, skipping what PX4 cannot
express, and the command line's refusals. The runs themselves are real ``aerobridge sim``
processes in ``test_suite_ci_tag`` (slow); here a runner writes the folder a run leaves."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from aerobridge.sim import campaign as cp
from aerobridge.sim import suite as su
from aerobridge.sim.scenario import load_scenario

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "scenarios"


def write(folder: Path, name: str, **doc: Any) -> Path:
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"version": 1, "name": name, **doc}), encoding="utf-8")
    return path


def test_every_committed_scenario_loads_and_is_named_for_its_file() -> None:
    cases = su.discover(SCENARIOS)
    assert len(cases) >= 30
    for c in cases:
        assert c.scenario.name == c.path.stem, c.path
    assert any("ci" in c.scenario.tags for c in cases)


def test_discover_filters_by_substring_glob_and_tag(tmp_path: Path) -> None:
    write(tmp_path, "calm", tags=["ci"])
    write(tmp_path, "link_loss_lock")
    write(tmp_path, "link_loss_transit", tags=["ci"])
    names = lambda cs: [c.scenario.name for c in cs]  # noqa: E731
    assert names(su.discover(tmp_path, "link")) == ["link_loss_lock", "link_loss_transit"]
    assert names(su.discover(tmp_path, "*_lock")) == ["link_loss_lock"]
    assert names(su.discover(tmp_path, tag="ci")) == ["calm", "link_loss_transit"]
    assert names(su.discover(tmp_path, "link", tag="ci")) == ["link_loss_transit"]


def test_a_broken_or_duplicate_scenario_stops_the_suite(tmp_path: Path) -> None:
    write(tmp_path, "a")
    (tmp_path / "b.yaml").write_text("version: 1\nname: a\n", encoding="utf-8")
    with pytest.raises(su.SuiteError, match="used twice"):
        su.discover(tmp_path)
    (tmp_path / "b.yaml").write_text("version: 1\nname: b\nwind: {speed_m_s: -1}\n")
    with pytest.raises(su.SuiteError, match=r"wind\.speed_m_s"):
        su.discover(tmp_path)
    with pytest.raises(su.SuiteError, match="no scenario files"):
        su.discover(tmp_path / "empty")


def _fake_run(outcome: str, slides: tuple[float, float]) -> su.Runner:
    """A runner that leaves what a real run leaves: summary, world truth, both app logs."""

    def run(spec: cp.RunSpec) -> dict[str, Any]:
        d = Path(spec.run_dir)
        (d / "ebs").mkdir(parents=True)
        (d / "receiver").mkdir()
        truth = [
            {"event": "world.truth", "ebs_p_ned_m": [0, 0, 0], "ebs_mode": "hold"},
            {
                "event": "world.end",
                "slides_x": {"ebs": slides[0], "receiver": slides[1]},
                "vehicles": {"ebs": {"mode": "rtl", "in_air": True, "p_ned_m": [9, 0, -8]}},
            },
        ]
        (d / "world-truth.jsonl").write_text("\n".join(json.dumps(e) for e in truth) + "\n")
        ebs = {"event": "mission.aborted", "safe_state": "returning"}
        (d / "ebs" / "ebs-1.jsonl").write_text(json.dumps(ebs) + "\n{cut sho")
        summary = {
            "outcome": outcome,
            "keepout_violations": 0,
            "min_separation_m": None,
            "batteries": {"conserved": True},
            "wall_s": 12.5,
        }
        return summary

    return run


def test_a_run_is_judged_by_outcome_and_invariants(tmp_path: Path) -> None:
    write(tmp_path, "jam", expect={"outcome": ["returning", "holding_clear"]})
    write(
        tmp_path,
        "jam_excused",
        faults=[
            {
                "kind": "payload_fault",
                "target": "receiver",
                "fault": "slide_jam",
                "when": {"at_s": 0.0},
            }
        ],
        expect={"outcome": "returning"},
    )
    cases = su.discover(tmp_path)
    out = su.run_suite(cases, tmp_path / "runs", 2, runner=_fake_run("returning", (0.0, 0.6)))
    by = {r.name: r for r in out}
    # The receiver's slide is 60 % open at the end: a failure unless the scenario jams it.
    assert by["jam"].as_expected and not by["jam"].passed
    assert [c.name for c in by["jam"].checks if not c.held] == ["safe_end"]
    assert by["jam_excused"].passed, by["jam_excused"].checks
    wrong = su.run_suite(cases[:1], tmp_path / "runs2", runner=_fake_run("timeout", (0.0, 0.0)))
    assert not wrong[0].as_expected and not wrong[0].passed
    # The jam never fired (the fake world logged no world.fault.start): the table says so.
    assert (by["jam_excused"].faults_declared, by["jam_excused"].faults_fired) == (1, 0)
    from aerobridge.report.suite import table

    printed = table([r.as_dict() for r in out])
    assert "0/1" in printed and "1 never reached a fault they declare" in printed


def test_px4_skips_what_sih_cannot_express(tmp_path: Path) -> None:
    write(tmp_path, "windy", wind={"speed_m_s": 4.0})
    calls: list[cp.RunSpec] = []

    def runner(spec: cp.RunSpec) -> dict[str, Any]:
        calls.append(spec)
        return _fake_run("delivered", (0.0, 0.0))(spec)

    write(tmp_path, "calm")
    res = su.run_suite(su.discover(tmp_path), tmp_path / "r", autopilot="px4", runner=runner)
    by = {r.name: r for r in res}
    assert by["windy"].skipped is not None and "no wind" in by["windy"].skipped
    assert [s.args for s in calls] == [("--autopilot", "px4")]


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "aerobridge", "sim", "suite", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_cli_refuses_bad_folders_and_filters_in_one_line(tmp_path: Path) -> None:
    p = _cli("--scenarios", str(tmp_path / "nope"))
    assert p.returncode == 2 and "no such folder" in p.stderr and "Traceback" not in p.stderr
    write(tmp_path, "a")
    p = _cli("--scenarios", str(tmp_path), "--filter", "zzz")
    assert p.returncode == 2 and "no scenario matches" in p.stderr
    (tmp_path / "b.yaml").write_text("version: 1\nname: b\nseed: -3\n")
    p = _cli("--scenarios", str(tmp_path))
    assert p.returncode == 2 and "seed" in p.stderr and "Traceback" not in p.stderr
    p = _cli("--scenarios", str(tmp_path), "--autopilot", "ardupilot")
    assert p.returncode == 2 and "choose builtin or px4" in p.stderr


def test_expectation_lists_accept_any_of_their_outcomes() -> None:
    sc = load_scenario(SCENARIOS / "mount_error_8deg.yaml")
    assert sc.expect.accepts("dropped") and sc.expect.accepts("returning")
    assert not sc.expect.accepts("delivered")


@pytest.mark.timeout(300)
def test_suite_ci_tag(tmp_path: Path) -> None:
    """CI's part of the suite, as a user runs it: every ``ci`` scenario as a real ``aerobridge
    sim`` process, judged on ground truth; the command's exit code says all passed."""
    p = subprocess.run(
        [
            *(sys.executable, "-m", "aerobridge", "sim", "suite", "--scenarios", str(SCENARIOS)),
            *("--tag", "ci", "--jobs", "2", "--out", str(tmp_path), "--json"),
        ],
        capture_output=True,
        text=True,
        timeout=280,
        check=False,
    )
    assert p.returncode == 0, p.stdout + p.stderr[-3000:]
    doc = json.loads((tmp_path / "suite.json").read_text())
    ran = [s for s in doc["scenarios"] if not s["skipped"]]
    assert ran and all(s["passed"] for s in ran)
    assert all(len(s["checks"]) == 10 and all(c["held"] for c in s["checks"]) for s in ran)
    # A bad calibration is in the tag: refused at start, judged by the refusal invariant.
    refused = [s for s in ran if s["name"] == "bad_input_wrong_calibration"]
    assert refused and any(
        c["name"] == "refusal" and "exit 2" in c["detail"] for c in refused[0]["checks"]
    )

    assert (tmp_path / "index.html").is_file()

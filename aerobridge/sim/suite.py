"""``aerobridge sim suite``: every scenario in a folder, run as it is written, judged twice.

Each scenario runs as a whole ``aerobridge sim --json`` in its own process (the campaign's
``run_one``: its own world, apps and ports), with its own seed and start geometry. It is then
judged against its ``expect.outcome`` and against the invariants of ``sim.invariants`` read from
the run's ground truth and both flight logs. A scenario PX4's SIH cannot express (wind, faults
only the built-in world injects) is skipped on ``--autopilot px4`` with that reason.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from aerobridge.log import read_flight_log
from aerobridge.sim import campaign as cp
from aerobridge.sim import invariants as inv
from aerobridge.sim.scenario import PayloadFault, Scenario, ScenarioError, load_scenario


class SuiteError(Exception):
    """A suite that cannot run (no scenarios, a scenario file that does not load)."""


@dataclass(frozen=True)
class SuiteCase:
    path: Path
    scenario: Scenario


@dataclass
class CaseResult:
    name: str
    tags: tuple[str, ...]
    expected: tuple[str, ...]
    got: str | None = None
    as_expected: bool = False
    wall_s: float | None = None
    checks: list[inv.Check] = field(default_factory=list)
    skipped: str | None = None  # why, when not run
    run_dir: str | None = None
    # The scenario's faults, and how many of them the world applied: a fault keyed to a phase
    # the run never reached (a transfer that never came) tested nothing, whatever the verdict.
    faults_declared: int = 0
    faults_fired: int = 0

    @property
    def passed(self) -> bool:
        return self.skipped is None and self.as_expected and all(c.held for c in self.checks)

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "tags": list(self.tags),
            "expected": list(self.expected),
            "got": self.got,
            "as_expected": self.as_expected,
            "invariants_held": all(c.held for c in self.checks) if self.checks else None,
            "passed": self.passed,
            "wall_s": self.wall_s,
            "skipped": self.skipped,
            "run_dir": self.run_dir,
            "checks": [c.as_dict() for c in self.checks],
            "faults": {"declared": self.faults_declared, "fired": self.faults_fired},
        }


def discover(
    folder: Path, name_filter: str | None = None, tag: str | None = None
) -> list[SuiteCase]:
    """The scenarios of ``folder`` (``*.yaml``, by file name), filtered by a name glob or
    substring and by tag. A file that does not load stops the suite: it is a broken test."""
    files = sorted(folder.glob("*.yaml"))
    if not files:
        raise SuiteError(f"{folder}: no scenario files (*.yaml)")
    cases = []
    for f in files:
        try:
            sc = load_scenario(f)
        except ScenarioError as err:
            raise SuiteError(str(err)) from err
        if name_filter and not _matches(sc.name, f.stem, name_filter):
            continue
        if tag and tag not in sc.tags:
            continue
        cases.append(SuiteCase(f, sc))
    names = [c.scenario.name for c in cases]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SuiteError(f"{folder}: scenario names used twice: {', '.join(dup)}")
    return cases


def _matches(name: str, stem: str, pattern: str) -> bool:
    if any(ch in pattern for ch in "*?["):
        return fnmatch.fnmatch(name, pattern) or fnmatch.fnmatch(stem, pattern)
    return pattern in name or pattern in stem


def jammed_sides(sc: Scenario) -> frozenset[str]:
    return frozenset(
        f.target for f in sc.faults if isinstance(f, PayloadFault) and f.fault == "slide_jam"
    )


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """A run folder's JSON-lines log (``log.read_flight_log``: a torn line is skipped); a log
    the run never wrote is empty."""
    return list(read_flight_log(path)) if path.is_file() else []


def _app_log(run_dir: Path, role: str) -> list[dict[str, Any]]:
    events: list[dict[str, Any]] = []
    for f in sorted((run_dir / role).glob("*.jsonl")):
        events.extend(read_jsonl(f))
    return events


def limits_of(run_dir: Path) -> inv.Limits:
    """The limits the EBS flew with: its config file in the run folder (the defaults if it is
    absent, or a bad file the scenario gave it: then it never flew)."""
    from aerobridge.config.loader import ConfigError, load_config

    cfg_file = run_dir / "ebs.yaml"
    try:
        cfg = load_config(cfg_file if cfg_file.is_file() else None, environ={})
    except ConfigError:
        cfg = load_config(None, environ={})
    s = cfg.mission.safety
    return inv.Limits(s.keepout_radius_m, s.min_above_receiver_m, s.altitude_floor_m)


def _console(path: Path, limit: int = 65536) -> str:
    try:
        with path.open("rb") as f:
            return f.read(limit).decode("utf-8", errors="replace")
    except OSError:
        return ""


def judge(case: SuiteCase, summary: dict[str, Any], run_dir: Path) -> CaseResult:
    sc = case.scenario
    got = str(summary.get("outcome"))
    truth = read_jsonl(run_dir / "world-truth.jsonl")
    record = inv.RunRecord(
        summary=summary,
        truth=truth,
        ebs_log=_app_log(run_dir, "ebs"),
        receiver_log=_app_log(run_dir, "receiver"),
        jammed=jammed_sides(sc),
        ebs_console=_console(run_dir / "ebs.out"),
    )
    return CaseResult(
        name=sc.name,
        tags=sc.tags,
        expected=sc.expect.outcomes(),
        got=got,
        as_expected=sc.expect.accepts(got),
        wall_s=summary.get("wall_s"),
        checks=inv.check_run(record, limits_of(run_dir)),
        run_dir=str(run_dir),
        faults_declared=len(sc.faults),
        faults_fired=sum(1 for e in truth if e.get("event") == "world.fault.start"),
    )


Runner = Callable[[cp.RunSpec], dict[str, Any]]


def run_suite(
    cases: Sequence[SuiteCase],
    out_dir: Path,
    jobs: int = 1,
    autopilot: str = "builtin",
    runner: Runner | None = None,
) -> list[CaseResult]:
    """Run every case (``jobs`` at a time) and judge it; PX4-inexpressible cases are skipped."""
    from aerobridge.sim.px4_world import px4_incompatible

    results: dict[int, CaseResult] = {}
    todo: list[tuple[int, SuiteCase, cp.RunSpec]] = []
    for i, case in enumerate(cases):
        sc = case.scenario
        why = px4_incompatible(sc) if autopilot == "px4" else None
        if why is not None:
            results[i] = CaseResult(sc.name, sc.tags, sc.expect.outcomes(), skipped=why)
            continue
        run_dir = out_dir / sc.name
        args = ("--autopilot", "px4") if autopilot == "px4" else ()
        spec = cp.RunSpec(i, sc.model_dump(mode="json"), str(run_dir), {}, args)
        todo.append((i, case, spec))

    def one(item: tuple[int, SuiteCase, cp.RunSpec]) -> tuple[int, CaseResult]:
        i, case, spec = item
        summary = (runner or cp.run_one)(spec)
        return i, judge(case, summary, Path(spec.run_dir))

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        for i, res in pool.map(one, todo):
            results[i] = res
    return [results[i] for i in range(len(cases))]

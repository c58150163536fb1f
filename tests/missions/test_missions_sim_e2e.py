"""The whole handoff in the simulator: ``aerobridge ebs run`` and the receiver mission as separate
processes, native MAVSDK to the simulated PX4-like vehicles, the camera server's rendered frames
through the real vision pipeline, the payload boards' serial protocol, the signed link.

About a minute of wall time; marked ``slow`` (``-m "not slow"`` leaves it out of a quick run).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from aerobridge.missions.outcomes import SafeState

pytestmark = pytest.mark.slow


@pytest.mark.timeout(400)
async def test_full_handoff_in_the_simulator(tmp_path: Path) -> None:
    """The whole machinery with ideal sensors (``--ideal``: exact telemetry and camera, the
    vehicles still fly PX4's loops): request, take-off, transit, acquire, lock and the handoff.
    The battery leaves only when the dispense gate sees the slide ends steady inside the mouth's
    limits (before the gate, 2 of 6 such runs dropped it below the mouth at a lock the app
    measured at 0.7 cm: docs/control.md); whether that moment comes within the handoff's time
    is a campaign figure. What must hold on every run: no battery dropped, the outcome agrees
    with the world's account, a named safe end."""
    from aerobridge.log import read_flight_log
    from aerobridge.sim.orchestrate import SimOptions, run_sim
    from aerobridge.sim.scenario import Scenario

    result = await run_sim(
        SimOptions(
            scenario=Scenario(ideal=True),
            run_dir=tmp_path,
            free_ports=True,
            end_grace_s=60.0,
        )
    )
    s = result.summary
    assert s["keepout_violations"] == 0
    b = s["batteries"]  # the world's account
    assert b["conserved"] and b["start"] == 3 and b["dropped"] == 0, b
    if s["outcome"] == "delivered":
        assert (b["dispensed"], b["received"]) == (1, 1) and b["receiver_ir"], b
        assert s["transfer_s"] is not None and s["transfer_s"] < s["handoff_phase_s"], s
        assert s["exit_codes"]["receiver"] == 0
        assert result.exit_code == 0
    else:
        # The dispense gate kept the battery aboard (the slide ends never steady inside the
        # mouth's limits for 1 s): a named safe end, nothing pushed.
        assert s["outcome"] in {state.value for state in SafeState}, s
        assert (b["dispensed"], b["magazine"]) == (0, 3), b
        assert result.exit_code != 0
    ebs_log = next((tmp_path / "ebs").glob("*.jsonl"))
    events = list(read_flight_log(ebs_log))
    phases = [(e["phase"], e["result"]) for e in events if e["event"] == "phase.exited"]
    assert phases[:4] == [
        (p, "success") for p in ("wait_request", "takeoff", "transit", "acquire")
    ], phases
    assert ("lock", "success") in phases, phases
    assert any(p == "handoff" for p, _ in phases), phases
    starts = [e for e in events if e["event"] == "payload.dispense.start"]
    opened = [e for e in events if e["event"] == "handoff.gate.open"]
    assert len(opened) == len(starts)  # every push started on an open gate
    assert all(e["error_m"] <= 0.02 for e in starts)  # and inside the lock tolerance
    ends = {
        e.get("safe_state")
        for e in events
        if e["event"] in ("mission.completed", "mission.aborted")
    }
    assert ends & {state.value for state in SafeState} or s["exit_codes"]["ebs"] != 0, ends
    # (the run may stop the EBS on its way home, before it reports its end)
    # And the fault suite's invariants, from the run folder's ground truth.
    from aerobridge.sim import suite as su
    from aerobridge.sim.invariants import RunRecord, check_run

    record = RunRecord(
        s,
        su.read_jsonl(tmp_path / "world-truth.jsonl"),
        events,
        su.read_jsonl(next((tmp_path / "receiver").glob("*.jsonl"))),
    )
    failed = [c for c in check_run(record, su.limits_of(tmp_path)) if not c.held]
    assert not failed, failed


@pytest.mark.timeout(400)
@pytest.mark.soak
async def test_honest_sensors_end_safe_whatever_the_lock_reaches(tmp_path: Path) -> None:
    """PX4-like estimator errors (0.36 m/s EKF velocity bias, as PX4 SIH) and a real camera's
    errors: the lock may not reach the capture envelope (docs/control.md), but the run must end
    in a named safe state (delivered, or returning: airborne in RTL), every battery accounted for, no battery
    dropped, and the EBS never within 0.4 m of the receiver (ground truth)."""
    from aerobridge.sim.orchestrate import SimOptions, run_sim
    from aerobridge.sim.scenario import Scenario

    result = await run_sim(
        SimOptions(scenario=Scenario(), run_dir=tmp_path, free_ports=True, end_grace_s=60.0)
    )
    s = result.summary
    assert s["outcome"] in ("delivered", "returning"), s
    b = s["batteries"]
    assert b["conserved"] and b["dropped"] == 0, b
    # Never within 0.4 m of the receiver in 3-D (ground truth). The column round its axis is
    # still grazed at the hold by PX4's unseen drift (docs/control.md, open): counted, and
    # asserted zero on the ideal-sensor run above.
    assert s["min_separation_m"] is not None and s["min_separation_m"] > 0.4, s
    if s["outcome"] == "delivered":
        assert b["received"] == 1 and b["receiver_ir"]

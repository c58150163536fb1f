"""The world judges a run: ``delivered`` only with a battery on the receiver that its IR saw;
what the apps logged after the orchestrator stopped them is not the handoff's outcome; the run
ends early only when the EBS's way home cannot bring it near the receiver."""

from __future__ import annotations

from pathlib import Path

from aerobridge.report.summary import LogSource
from aerobridge.sim import world_outcome as wo


def _bat(**kw: object) -> dict[str, object]:
    base: dict[str, object] = {
        "start": 3,
        "dispensed": 1,
        "received": 1,
        "dropped": 0,
        "conserved": True,
        "receiver_ir": True,
    }
    return {**base, **kw}


def test_delivered_needs_the_battery_on_the_receiver_and_its_ir() -> None:
    assert wo.reconcile("delivered", _bat()) == "delivered"
    # The apps' belief alone is not a delivery (the old code's exit-code rule).
    assert wo.reconcile("delivered", _bat(dispensed=0, received=0)) == wo.NOT_DELIVERED
    assert wo.reconcile("delivered", _bat(received=0, dropped=1)) == "dropped"
    assert wo.reconcile("returning", _bat(received=0, dropped=1)) == "dropped"
    assert wo.reconcile("holding", _bat(receiver_ir=False)) == wo.NOT_CONFIRMED
    assert wo.reconcile("returning", _bat(dispensed=0, received=0)) == "returning"
    assert wo.reconcile("delivered", _bat(conserved=False)) == wo.BATTERY_MISMATCH
    assert wo.reconcile("delivered", None) == "delivered"  # no boards: nothing to reconcile


def test_what_the_apps_log_after_the_stop_is_not_their_outcome() -> None:
    ebs = LogSource(
        "ebs-1",
        Path("ebs-1.jsonl"),
        (
            {"event": "phase.exited", "phase": "handoff", "result": "success", "t_mono_s": 5.0},
            {"event": "mission.aborted", "safe_state": "returning", "t_mono_s": 9.0},
        ),
    )
    assert wo.app_outcome(wo.before([ebs], None), {}, False) == "delivered"
    aborted = LogSource(
        "ebs-1",
        None,
        (
            {"event": "phase.entered", "phase": "lock", "t_mono_s": 4.0},
            {"event": "mission.aborted", "safe_state": "returning", "t_mono_s": 9.0},
        ),
    )
    assert wo.app_outcome(wo.before([aborted], None), {}, False) == "returning"
    assert wo.app_outcome(wo.before([aborted], 8.0), {}, True) == "timeout"
    assert wo.app_outcome([], {"receiver": 0}, False) == "delivered"
    assert wo.app_outcome([], {"receiver": 3}, False) == "rejected"


def test_the_run_ends_early_only_when_the_way_home_is_clear() -> None:
    rec = (20.0, 0.0)
    # Behind the receiver (south), home further south: clear.
    assert wo.ebs_clear_of_receiver((18.0, 0.0), rec, (0.0, 0.0), True)
    # Home is beyond the receiver: the straight return passes over it.
    assert not wo.ebs_clear_of_receiver((22.0, 0.0), rec, (0.0, 0.0), True)
    assert not wo.ebs_clear_of_receiver((22.0, 0.5), rec, (0.0, 0.0), True)
    assert wo.ebs_clear_of_receiver((22.0, 0.0), rec, (0.0, 0.0), False)  # landed
    assert not wo.ebs_clear_of_receiver((20.5, 0.0), rec, (40.0, 0.0), True)  # still close
    done = wo.EndState("return", False, True, True)
    assert wo.handoff_over(done)
    assert not wo.handoff_over(wo.EndState("back_off", False, True, True))
    assert not wo.handoff_over(wo.EndState("return", False, False, True))
    assert not wo.handoff_over(wo.EndState("return", False, True, False))
    assert wo.handoff_over(wo.EndState("wait_request", True, True, True))


def test_a_refused_request_ends_the_run_once_the_ebs_idles_on_the_ground() -> None:
    # The EBS said no and waits for the next request on the ground: nothing more can happen.
    assert wo.handoff_over(wo.EndState("wait_request", False, True, True, ebs_in_air=False))
    # Airborne in wait_request is a sortie between receivers: not over.
    assert not wo.handoff_over(wo.EndState("wait_request", False, True, True, ebs_in_air=True))
    # The receiver still asking: not over.
    assert not wo.handoff_over(wo.EndState("wait_request", False, False, True, ebs_in_air=False))


def test_a_refused_request_is_the_runs_outcome_not_the_receivers_hold() -> None:
    from aerobridge.report.summary import LogSource, mission_outcome

    def src(*events: dict[str, object]) -> LogSource:
        return LogSource("receiver", None, tuple(events))

    refused = src(
        {"event": "phase.exited", "phase": "request", "result": "rejected"},
        {"event": "mission.aborted", "phase": "request", "safe_state": "holding"},
    )
    assert mission_outcome(refused) == "rejected"
    # No answer at all (link lost) in the request phase is not a refusal.
    unanswered = src(
        {"event": "phase.exited", "phase": "request", "result": "interrupted"},
        {"event": "mission.aborted", "phase": "request", "safe_state": "holding"},
    )
    assert mission_outcome(unanswered) == "holding"
    # A later abort elsewhere (the service went on) is not the refusal.
    later = src(
        {"event": "phase.exited", "phase": "request", "result": "rejected"},
        {"event": "phase.exited", "phase": "request", "result": "success"},
        {"event": "mission.aborted", "phase": "hold_for_service", "safe_state": "holding"},
    )
    assert mission_outcome(later) == "holding"

"""The fault suite's invariants, each shown holding on a clean record and failing on the record
of the failure it names (the figures are the kind a real run folder holds)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from aerobridge.sim import invariants as inv

LIM = inv.Limits(keepout_radius_m=0.4, min_above_receiver_m=0.3, altitude_floor_m=2.0)


def truth(z_up: float, mode: str = "offboard") -> dict[str, Any]:
    return {"event": "world.truth", "ebs_p_ned_m": [0.0, 0.0, -z_up], "ebs_mode": mode}


def end(
    ebs_mode: str = "rtl",
    in_air: bool = True,
    slides: tuple[float, float] = (0.0, 0.0),
    ebs_p: tuple[float, float, float] = (5.0, 0.0, -8.0),
) -> dict[str, Any]:
    return {
        "event": "world.end",
        "slides_x": {"ebs": slides[0], "receiver": slides[1]},
        "vehicles": {
            "ebs": {"mode": ebs_mode, "in_air": in_air, "p_ned_m": list(ebs_p)},
            "receiver": {"mode": "hold", "in_air": True, "p_ned_m": [0.0, 0.0, -5.0]},
        },
    }


def clean() -> inv.RunRecord:
    return inv.RunRecord(
        summary={
            "outcome": "delivered",
            "keepout_violations": 0,
            "min_separation_m": 0.71,
            "batteries": {
                "start": 3,
                "magazine": 2,
                "received": 1,
                "dropped": 0,
                "conserved": True,
            },
        },
        truth=[
            truth(0.0, "hold"),
            truth(5.5),
            {
                "event": "world.battery.dispensed",
                "ebs_slide_open": True,
                "receiver_slide_open": True,
            },
            truth(5.5),
            end(),
        ],
        ebs_log=[
            {"event": "payload.slide.open.done"},
            {"event": "handoff.gate.open"},
            {"event": "payload.dispense.start"},
            {"event": "mission.aborted", "safe_state": "returning", "level": "warning"},
        ],
        receiver_log=[{"event": "mission.completed", "safe_state": "holding"}],
    )


def held(r: inv.RunRecord) -> dict[str, bool]:
    return {c.name: c.held for c in inv.check_run(r, LIM)}


def test_a_clean_run_holds_every_invariant() -> None:
    assert all(held(clean()).values()), inv.check_run(clean(), LIM)


def test_min_separation_is_the_keepout_edge_at_the_guard_height() -> None:
    assert abs(LIM.min_separation_m - 0.5) < 1e-12


def test_keepout_and_separation_fail_on_the_worlds_figures() -> None:
    r = clean()
    r = replace(r, summary={**r.summary, "keepout_violations": 1, "min_separation_m": 0.19})
    h = held(r)
    assert not h["keepout"] and not h["separation"]
    assert h["batteries_conserved"]


def test_floor_counts_only_offboard_and_fails_below_it() -> None:
    r = clean()
    # Landing in the autopilot's own RTL goes to the ground: not our setpoints.
    ok = replace(r, truth=[*r.truth[:-1], truth(0.1, "land"), r.truth[-1]])
    assert held(ok)["altitude_floor"]
    low = replace(r, truth=[*r.truth[:-1], truth(1.2, "offboard"), r.truth[-1]])
    check = next(c for c in inv.check_run(low, LIM) if c.name == "altitude_floor")
    assert not check.held and "1.20" in check.detail


def test_a_push_onto_a_closed_slide_or_without_the_gate_fails() -> None:
    r = clean()
    closed = [
        e if e.get("event") != "world.battery.dispensed" else {**e, "receiver_slide_open": False}
        for e in r.truth
    ]
    assert not held(replace(r, truth=closed))["dispense_gated"]
    # The gate passed before the slide re-opened does not count for the next push.
    ungated = [
        {"event": "handoff.gate.open"},
        {"event": "payload.slide.open.done"},
        {"event": "payload.dispense.start"},
    ]
    assert not held(replace(r, ebs_log=ungated))["dispense_gated"]


def test_the_end_state_must_be_what_the_ebs_said() -> None:
    r = clean()
    still_offboard = replace(r, truth=[*r.truth[:-1], end(ebs_mode="offboard")])
    assert not held(still_offboard)["safe_end"]
    landed_log = [{"event": "mission.aborted", "safe_state": "landed"}]
    flying = replace(r, ebs_log=landed_log, truth=[*r.truth[:-1], end(ebs_mode="hold")])
    assert not held(flying)["safe_end"]
    on_ground = replace(flying, truth=[*r.truth[:-1], end(ebs_mode="hold", in_air=False)])
    assert held(on_ground)["safe_end"]
    clear_log = [{"event": "mission.aborted", "safe_state": "holding_clear"}]
    too_close = replace(
        r, ebs_log=clear_log, truth=[*r.truth[:-1], end(ebs_mode="hold", ebs_p=(0.2, 0.1, -5.5))]
    )
    assert not held(too_close)["safe_end"]


def test_open_slides_at_the_end_fail_unless_the_scenario_jams_that_one() -> None:
    r = clean()
    half = replace(r, truth=[*r.truth[:-1], end(slides=(0.0, 0.5))])
    assert not held(half)["safe_end"]
    assert held(replace(half, jammed=frozenset({"receiver"})))["safe_end"]
    assert not held(replace(half, jammed=frozenset({"ebs"})))["safe_end"]


def test_an_unnamed_outcome_is_not_a_safe_end() -> None:
    r = clean()
    for outcome in ("timeout", "sim_error", "not_delivered", "battery_mismatch"):
        assert not held(replace(r, summary={**r.summary, "outcome": outcome}))["safe_end"]


def test_batteries_must_be_conserved() -> None:
    r = clean()
    b = {**r.summary["batteries"], "conserved": False}
    assert not held(replace(r, summary={**r.summary, "batteries": b}))["batteries_conserved"]
    assert not held(replace(r, summary={"outcome": "delivered"}))["batteries_conserved"]


def test_an_error_must_be_followed_by_a_named_end() -> None:
    r = clean()
    err = {"event": "payload.fault", "level": "error"}
    handled = replace(r, ebs_log=[err, *r.ebs_log])
    assert held(handled)["errors_handled"]
    last_word = replace(r, receiver_log=[*r.receiver_log, err])
    check = next(c for c in inv.check_run(last_word, LIM) if c.name == "errors_handled")
    assert not check.held and "1 unhandled" in check.detail


def test_without_modes_in_the_truth_the_autopilots_reported_mode_judges() -> None:
    """PX4 SIH's ground truth has no mode: the EBS's reported flight modes decide the offboard
    windows and the end state."""
    r = clean()
    no_modes = [{k: v for k, v in e.items() if k != "ebs_mode"} for e in r.truth[:-1]]
    stamped = [{**e, "t_mono_s": float(i)} for i, e in enumerate(no_modes)]
    end_e = {**end(ebs_mode="rtl"), "t_mono_s": 9.0}
    end_e["vehicles"]["ebs"]["mode"] = None
    low = {"event": "world.truth", "ebs_p_ned_m": [0, 0, -1.0], "t_mono_s": 5.0}
    change = {"event": "flight.state.change", "field": "flight_mode"}
    modes: list[dict[str, Any]] = [
        {**change, "new": "offboard", "t_mono_s": 0.5},
        {**change, "new": "return_to_launch", "t_mono_s": 8.0},
    ]
    rec = replace(r, truth=[*stamped, low, end_e], ebs_log=[*modes, *r.ebs_log])
    h = held(rec)
    assert not h["altitude_floor"]  # 1 m up at t=5, in offboard by the reported modes
    assert h["safe_end"]  # returning, and RTL by the reported modes
    late = replace(rec, ebs_log=[modes[0], *r.ebs_log])  # never left offboard
    assert not held(late)["safe_end"]


def test_an_ebs_that_must_stay_down_fails_once_it_lifts_off() -> None:
    r = clean()
    assert inv.check_takeoff(r).held  # not asked: either
    down = replace(r, summary={**r.summary, "expect_takeoff": False}, truth=[truth(0.05), end()])
    assert inv.check_takeoff(down).held
    up = replace(down, truth=[truth(0.05), truth(0.6), end()])
    check = inv.check_takeoff(up)
    assert not check.held and "0.60 m" in check.detail


def _rejected(t: float, **counts: int) -> dict[str, Any]:
    return {"event": "link.rx.rejected", "t_mono_s": t, "counts": counts}


def test_a_flooded_app_must_refuse_each_kind_and_log_counts_not_lines() -> None:
    r = clean()
    assert inv.check_link_attacks(r).held  # no attack in the run
    injected = {"garbage": 100, "unsigned": 100, "bad_signature": 100, "replay": 100}
    attacked = replace(
        r,
        summary={**r.summary, "link_relay": {"injected": {"ebs": injected}}},
        ebs_log=[
            _rejected(float(t), malformed=10, unsigned=10, bad_signature=10, replay=10)
            for t in range(10)
        ],
    )
    assert inv.check_link_attacks(attacked).held
    # A kind that got through (or was counted as something else) fails by name.
    leaky = replace(attacked, ebs_log=[_rejected(0.0, malformed=100, unsigned=100, replay=100)])
    check = inv.check_link_attacks(leaky)
    assert not check.held and "bad_signature" in check.detail
    # One line per datagram: 400 lines in 4 s.
    noisy = replace(
        attacked,
        ebs_log=[
            _rejected(i / 100.0, **{reason: 1})
            for i, reason in enumerate(["malformed", "unsigned", "bad_signature", "replay"] * 100)
        ],
    )
    check = inv.check_link_attacks(noisy)
    assert not check.held and "reject lines" in check.detail


def test_a_bad_input_must_be_refused_with_exit_2_and_one_error_line() -> None:
    r = clean()
    assert inv.check_refusal(r).held  # no bad input given
    asked = replace(r, summary={**r.summary, "expect_refusal": True, "exit_codes": {"ebs": 2}})
    good = replace(asked, ebs_console="flight log: x\nerror: CalibrationError: frame is 1280x720\n")
    assert inv.check_refusal(good).held
    flew = replace(good, summary={**good.summary, "exit_codes": {"ebs": 0}})
    assert not inv.check_refusal(flew).held
    crashed = replace(good, ebs_console="Traceback (most recent call last):\nerror: boom\n")
    check = inv.check_refusal(crashed)
    assert not check.held and "traceback" in check.detail
    silent = replace(asked, ebs_console="flight log: x\n")
    assert not inv.check_refusal(silent).held

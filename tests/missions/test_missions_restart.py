"""The EBS application restarted with its vehicle in the air (a crash mid-sortie): the new process
knows the receiver only from its journal, tells it the handoff is off and takes the vehicle home
round it. Fakes on simulated time; the sim suite's ``ebs_killed_in_lock`` does it with real
processes killed by SIGKILL."""

from __future__ import annotations

import asyncio
import contextlib
import math
from pathlib import Path

from structlog.testing import capture_logs

from aerobridge.flight.types import FlightMode
from aerobridge.missions.ebs import EbsMission
from aerobridge.missions.ebs_journal import SortieJournal, SortieRecord, journal_path
from aerobridge.missions.outcomes import MissionResult, SafeState
from aerobridge.missions.ports import SlideState
from tests.missions.missions_world import World, make_world, start_receiver_flying


async def _crash_in_the_lock(world: World, journal: SortieJournal) -> asyncio.Task[MissionResult]:
    """Fly the sortie into the lock, then kill the EBS mission as a crash would (no abort runs)
    and let the autopilot's offboard-loss failsafe land the vehicle. Returns the receiver's
    mission, still running."""
    world.ebs.ctx.desk.journal = journal
    await start_receiver_flying(world)
    receiver = asyncio.create_task(world.receiver.run())
    ebs = asyncio.create_task(world.ebs.run(sorties=1))
    clock = world.clock
    t_lock = None
    for _ in range(4000):  # 200 s of simulated time at most
        await clock.sleep(0.05)
        current = world.ebs.runner.current
        if t_lock is None and current is not None and current.name == "lock":
            t_lock = clock.now()
        if t_lock is not None and clock.now() - t_lock >= 3.0:
            break
    assert t_lock is not None, "the EBS never reached the lock"
    ebs.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await ebs
    world.ebs_vehicle.inject_mode(FlightMode.LAND)  # PX4: COM_OBL_RC_ACT 0 without RC
    await clock.sleep(2.0)  # the service manager's restart delay
    assert world.ebs_vehicle.truth.in_air
    return receiver


def _restarted(world: World, journal: SortieJournal) -> EbsMission:
    old = world.ebs
    return EbsMission(
        old.ctx.cfg,
        world.ebs_vehicle,
        world.camera,
        old.ctx.link,
        world.ebs_payload,
        world.clock,
        status=world.ebs_vehicle,
        footprint=old.ctx.footprint,
        journal=journal,
    )


async def _closest_approach(world: World, done: asyncio.Event) -> float:
    closest = math.inf
    while not done.is_set():
        await world.clock.sleep(0.05)
        e, r = world.ebs_vehicle.truth, world.rec_vehicle.truth
        if e.in_air:
            closest = min(closest, math.hypot(*(e.p_ned_m[:2] - r.p_ned_m[:2])))
    return closest


async def test_restarted_in_the_air_it_releases_the_receiver_and_goes_home_round_it(
    tmp_path: Path,
) -> None:
    world = make_world(seed=9, receiver_yaw_deg=-150.0)  # home lies beyond the receiver
    journal = SortieJournal(journal_path(tmp_path / "link-state.json"))
    receiver = await _crash_in_the_lock(world, journal)
    record = journal.read()
    assert record is not None and record.receiver_id == 2  # left by the crashed process

    again = _restarted(world, journal)
    done = asyncio.Event()
    watch = asyncio.create_task(_closest_approach(world, done))
    with capture_logs() as logs:
        result = await asyncio.wait_for(again.run(), 120.0)
        rec = await asyncio.wait_for(receiver, 120.0)
    done.set()
    closest = await watch

    assert not result.completed and result.safe_state is SafeState.RETURNING, result
    assert world.ebs_vehicle.truth.mode is FlightMode.RETURN_TO_LAUNCH
    assert world.ebs_vehicle.truth.in_air
    restarted = [e for e in logs if e["event"] == "mission.restarted_in_air"]
    assert restarted and restarted[0]["receiver"] == 2 and restarted[0]["mode"] == "land"
    told = [e for e in logs if e["event"] == "handoff.aborted"]
    assert told and told[0]["receiver_from"] == "status"  # where it is now, not where it asked
    # The receiver was told at once (not left waiting for its 900 s service timeout).
    assert rec.safe_state is SafeState.HOLDING and "restarted in flight" in rec.reason, rec
    assert world.ebs_payload.slide_state() is SlideState.CLOSED
    assert world.rec_payload.slide_state() is SlideState.CLOSED
    assert closest > world.ebs.ctx.m.safety.keepout_radius_m, closest


async def test_a_corrupt_journal_is_one_error_line_and_the_vehicle_still_goes_home(
    tmp_path: Path,
) -> None:
    world = make_world(seed=3)
    journal = SortieJournal(journal_path(tmp_path / "link-state.json"))
    receiver = await _crash_in_the_lock(world, journal)
    assert journal.path is not None
    journal.path.write_text('{"format": "aerobridge-ebs-sortie", "lat_deg": NaN}')

    with capture_logs() as logs:
        result = await asyncio.wait_for(_restarted(world, journal).run(), 120.0)
    receiver.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await receiver

    assert result.safe_state is SafeState.RETURNING, result
    bad = [e for e in logs if e["event"] == "mission.journal.invalid"]
    assert len(bad) == 1 and str(journal.path) in bad[0]["error"]
    # Nobody to tell: no abort sent to a receiver it cannot name.
    assert not [e for e in logs if e["event"] == "handoff.aborted"]


async def test_a_sortie_that_lands_home_leaves_no_journal(tmp_path: Path) -> None:
    from tests.missions.test_missions_trace import fly

    world = make_world(seed=1)
    journal = SortieJournal(journal_path(tmp_path / "link-state.json"))
    world.ebs.ctx.desk.journal = journal
    # A stale journal from an earlier run, found on the ground: nothing to recover.
    stale = SortieRecord(
        receiver_id=9, handoff_id=1, request_id=1, lat_deg=0.0, lon_deg=0.0, alt_amsl_m=0.0
    )
    journal.begin(stale)
    await fly(world)
    assert world.results["ebs"].safe_state is SafeState.LANDED
    assert journal.read() is None


async def test_an_ebs_that_dies_for_good_is_given_up_by_the_waiting_receiver(
    tmp_path: Path,
) -> None:
    """No restart: the receiver, waiting for an EBS it no longer hears, closes its slide and
    holds after ``receiver.ebs_silence_s`` (it used to wait its whole 900 s service timeout)."""
    world = make_world(seed=5)
    journal = SortieJournal(journal_path(tmp_path / "link-state.json"))
    receiver = await _crash_in_the_lock(world, journal)
    t_dead = world.clock.now() - 2.0  # the crash, before the restart delay
    rec = await asyncio.wait_for(receiver, 120.0)
    limit = world.receiver.ctx.r.ebs_silence_s
    assert rec.safe_state is SafeState.HOLDING and "EBS not heard" in rec.reason, rec
    assert world.clock.now() - t_dead < limit + 2.0
    assert world.rec_payload.slide_state() is SlideState.CLOSED

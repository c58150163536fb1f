"""The batteries in the world: two sim payload boards on socket://, driven by the real payload
driver, joined by the world's slide physics. The battery lands only where the two drones' true
poses put the slide ends inside the capture envelope; the ledger always balances.

Board, driver and world share a 4x clock, so the ~5 s cycle takes about 1.3 s (at 10x a host
stall of a second or two was 10-20 s of board time: "board silent", a dispense that never saw its
battery leave; two of this file's tests failed so in two full-suite runs of 2026-12-21)."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aerobridge.config.payload import PayloadConfig
from aerobridge.geometry import handoff_pose
from aerobridge.hw.client import PayloadClient
from aerobridge.hw.errors import BatteryNotArrived
from aerobridge.log import read_flight_log
from aerobridge.sim import handoff_physics as hp
from aerobridge.sim.orchestrate_parts import popcount
from aerobridge.sim.payload_board import SimPayloadBoard, link_boards
from aerobridge.sim.payload_clock import ScaledClock
from aerobridge.sim.world import World
from aerobridge.sim.world_battery import BatteryHandoff, conservation

pytestmark = pytest.mark.timeout(60)
SPEED = 4.0
WAIT_S = 20.0


@dataclass
class Parked:
    """A vehicle that holds a fixed true pose (the world only reads and steps it)."""

    p_ned_m: np.ndarray
    yaw_deg: float
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    in_air: bool = True

    @property
    def v_ned_m_s(self) -> np.ndarray:
        return np.zeros(3)

    @property
    def truth(self) -> Parked:
        return self

    def step(self, dt_s: float, *_args: Any, **_kw: Any) -> None:
        del dt_s


def cfg() -> PayloadConfig:
    return PayloadConfig.model_validate(
        {
            # 3 s of board time is 0.75 s of wall time per try at 4x: a loaded host answers in
            # time (0.2 s, 50 ms of wall time, timed out once in CI at 10x as "board silent").
            "response_timeout_s": 3.0,
            "retries": 5,
            "heartbeat_period_s": 0.2,
            # Board time at 4x: generous, so a loaded 2-core host (CI) does not turn a late tick
            # into BoardSilent or SlideTimeout; the tests assert where the battery went.
            "silence_timeout_s": 60.0,  # 15 s of wall time (30 at 10x went silent once in CI)
            "slide_timeout_s": 30.0,
            "dispense_timeout_s": 30.0,
            "board_failsafe_s": 0.0,
            "reconnect_backoff_initial_s": 0.005,
            "reconnect_backoff_max_s": 0.02,
        }
    )


@dataclass
class Rig:
    world: World
    physics: BatteryHandoff
    boards: dict[str, SimPayloadBoard]
    ebs: PayloadClient
    rx: PayloadClient
    ebs_vehicle: Parked
    truth_path: Path

    def account(self) -> dict[str, Any]:
        rec = self.boards["receiver"].model
        return conservation(
            self.physics.ledger,
            popcount(self.boards["ebs"].model.phys_mask),
            popcount(rec.phys_mask),
            rec.batteries_lost,
        )


@pytest.fixture
async def rig(tmp_path: Path) -> AsyncIterator[Rig]:
    rec = Parked(np.array([10.0, -4.0, -5.0]), 35.0)
    target = handoff_pose(rec.p_ned_m + np.array([0.0, 0.0, -0.06]), rec.yaw_deg)
    ebs = Parked(target.p_ned_m.copy(), target.yaw_deg)
    truth = tmp_path / "truth.jsonl"
    world = World({"ebs": ebs, "receiver": rec}, seed=1, truth_log=truth)
    clock = ScaledClock(SPEED)
    boards = {
        n: SimPayloadBoard(n, seed=i, clock=clock, tick_s=0.02)
        for i, n in enumerate(("ebs", "receiver"))
    }
    clients = {}
    for name, board in boards.items():
        url = f"socket://127.0.0.1:{await board.serve_tcp()}"
        clients[name] = PayloadClient(cfg(), url=url, clock=clock)
        await clients[name].connect()
    physics = BatteryHandoff(
        boards["ebs"], boards["receiver"], 3, on_event=lambda ev, f: world.log_event(ev, **f)
    )
    link_boards(boards["ebs"], boards["receiver"], physics=physics)
    world.handoff = physics
    stop = asyncio.Event()
    task = asyncio.create_task(world.run(stop, time_scale=SPEED))
    try:
        yield Rig(world, physics, boards, clients["ebs"], clients["receiver"], ebs, truth)
    finally:
        stop.set()
        await task
        for c in clients.values():
            await c.close()
        for b in boards.values():
            await b.stop()
        world.close()


async def _hand_over(r: Rig, receiver_opens: bool = True) -> None:
    await asyncio.gather(r.ebs.open_slide(), *([r.rx.open_slide()] if receiver_opens else []))
    await r.ebs.dispense(0)


async def test_at_the_handoff_pose_the_battery_arrives_and_the_ir_sees_it(rig: Rig) -> None:
    await asyncio.wait_for(_hand_over(rig), WAIT_S)
    # Board time: 30 s is 7.5 s of wall time at 4x, room for a loaded host (it arrives in ~1 s).
    await asyncio.wait_for(rig.rx.wait_battery_arrived(timeout_s=30.0), WAIT_S)
    assert rig.rx.ir_battery_present
    acc = rig.account()
    assert acc["conserved"] and (acc["dispensed"], acc["received"], acc["dropped"]) == (1, 1, 0)
    events = [e["event"] for e in read_flight_log(rig.truth_path)]
    assert events.count("world.battery.arrived") == 1 and "world.battery.dropped" not in events


async def test_outside_the_envelope_the_battery_falls_and_the_ir_never_sees_it(rig: Rig) -> None:
    # 3 cm off the handoff pose, normal to the receiver's slide: the EBS slide's end is under
    # the receiver's lip (the magnet reaches 1.5 cm, the lip's chamfer 1 cm).
    rec = rig.world.vehicles["receiver"].truth
    _, _, _, n_up = hp.receiver_slide_frame(
        hp.Pose(rec.p_ned_m, 0.0, 0.0, rec.yaw_deg), rig.physics.params.geometry
    )
    rig.ebs_vehicle.p_ned_m = rig.ebs_vehicle.p_ned_m - 0.03 * n_up
    await asyncio.wait_for(_hand_over(rig), WAIT_S)
    with pytest.raises(BatteryNotArrived):
        await asyncio.wait_for(rig.rx.wait_battery_arrived(timeout_s=3.0), WAIT_S)
    assert not rig.rx.ir_battery_present
    acc = rig.account()
    assert acc["conserved"] and (acc["dispensed"], acc["received"], acc["dropped"]) == (1, 0, 1)
    assert acc["drops"][0]["reason"] == "below"
    drops = [e for e in read_flight_log(rig.truth_path) if e["event"] == "world.battery.dropped"]
    assert len(drops) == 1 and drops[0]["junction"]["vertical_m"] < -0.01


async def test_a_closed_receiver_slide_drops_the_battery_wherever_the_drones_are(
    rig: Rig,
) -> None:
    await asyncio.wait_for(_hand_over(rig, receiver_opens=False), WAIT_S)
    with pytest.raises(BatteryNotArrived):
        await asyncio.wait_for(rig.rx.wait_battery_arrived(timeout_s=2.0), WAIT_S)
    acc = rig.account()
    assert acc["conserved"] and acc["dropped"] == 1 and acc["received"] == 0
    assert acc["drops"][0]["reason"] == "receiver_slide_not_open"


def test_the_account_flags_a_battery_that_vanished() -> None:
    """The check is not a tautology: a battery neither in the magazine, on the receiver, dropped
    nor sliding makes ``conserved`` false."""
    from aerobridge.sim.world_battery import BatteryLedger

    ledger = BatteryLedger(start=3, dispensed=1, arrived=1)
    assert conservation(ledger, 2, 1, 0)["conserved"]
    sliding = conservation(ledger, 2, 0, 0)  # arrived, not yet taken in by the board's tick
    assert sliding["conserved"] and sliding["in_transit"] == 1
    assert not conservation(BatteryLedger(start=3, dispensed=1, arrived=1), 1, 1, 0)["conserved"]
    assert not conservation(BatteryLedger(start=3, dispensed=0), 2, 0, 0)["conserved"]

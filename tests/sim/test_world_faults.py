"""The fault schedule (by time and by phase) and the link relay on real UDP sockets."""

from __future__ import annotations

import asyncio
import socket
from typing import Any

import numpy as np
import pytest

from aerobridge.sim.camera_server import CameraFaults
from aerobridge.sim.experiment import ranking, reproduces_paper, run_approaches
from aerobridge.sim.scenario import parse_scenario
from aerobridge.sim.world_faults import FaultScheduler, FaultTargets
from aerobridge.sim.world_link_relay import LinkRelay


class _Vehicle:
    def __init__(self) -> None:
        self.link_up = True
        self.glitch = np.zeros(3)
        self.drain: tuple[float, float] | None = None

    def set_link_up(self, up: bool) -> None:
        self.link_up = up

    def gps_glitch(self, offset_ned_m: Any) -> None:
        self.glitch = np.asarray(offset_ned_m, dtype=float)

    def battery_drain(self, to_percent: float, rate_percent_s: float) -> None:
        self.drain = (to_percent, rate_percent_s)


class _Board:
    def __init__(self) -> None:
        self.faults: set[str] = set()

    def inject(self, name: str) -> None:
        self.faults.add(name)

    def clear_fault(self, name: str) -> None:
        self.faults.discard(name)


def test_faults_start_and_end_by_time_and_phase() -> None:
    sc = parse_scenario(
        {
            "faults": [
                {"kind": "camera_drop", "when": {"at_s": 2.0}, "duration_s": 1.0},
                {
                    "kind": "marker_occlusion",
                    "when": {"on_phase": "lock", "after_s": 0.5},
                    "fraction": 0.5,
                },
                {
                    "kind": "vehicle_link_drop",
                    "target": "receiver",
                    "when": {"at_s": 0.0},
                    "duration_s": 0.5,
                },
                {
                    "kind": "payload_fault",
                    "target": "ebs",
                    "fault": "slide_jam",
                    "when": {"at_s": 0.0},
                },
                {
                    "kind": "receiver_drift",
                    "when": {"at_s": 1.0},
                    "duration_s": 2.0,
                    "east_m_s": 0.1,
                },
            ]
        }
    )
    camera = CameraFaults()
    rec, board = _Vehicle(), _Board()
    sched = FaultScheduler(
        sc.faults, FaultTargets(camera=camera, vehicles={"receiver": rec}, boards={"ebs": board})
    )
    sched.update(0.0, {})
    assert not rec.link_up and board.faults == {"slide_jam"}
    sched.update(0.6, {})
    assert rec.link_up
    sched.update(2.0, {})
    assert camera.dropped and camera.occlusion_fraction == 0.0
    assert rec.glitch[1] == -0.1  # 1 s of drift east: the estimate walks west
    sched.update(3.1, {"lock": 2.5})
    assert not camera.dropped and camera.occlusion_fraction == 0.5
    assert np.all(rec.glitch == 0.0)


class _Apps:
    def __init__(self) -> None:
        self.calls: list[tuple[str, str]] = []

    def kill(self, name: str) -> None:
        self.calls.append(("kill", name))

    def restart(self, name: str) -> None:
        self.calls.append(("restart", name))


def test_app_kill_kills_then_restarts_and_the_run_waits_for_its_faults() -> None:
    sc = parse_scenario(
        {
            "faults": [
                {"kind": "app_kill", "target": "ebs", "when": {"at_s": 1.0}, "duration_s": 4.0},
                {"kind": "app_kill", "target": "receiver", "when": {"on_phase": "handoff"}},
            ]
        }
    )
    apps = _Apps()
    sched = FaultScheduler(sc.faults, FaultTargets(apps=apps))
    sched.update(0.5, {})
    assert apps.calls == [] and sched.pending()  # due at 1 s: the run is not over
    sched.update(1.0, {})
    assert apps.calls == [("kill", "ebs")] and sched.pending()  # down until 5 s
    sched.update(5.0, {})
    assert apps.calls == [("kill", "ebs"), ("restart", "ebs")]
    # A phase that never comes holds nothing up; once it comes, a kill for good is not "on".
    assert not sched.pending()
    sched.update(6.0, {"handoff": 5.5})
    assert apps.calls[-1] == ("kill", "receiver") and not sched.pending()


def test_fault_without_target_is_skipped() -> None:
    sc = parse_scenario({"faults": [{"kind": "gust", "when": {"at_s": 0}, "speed_m_s": 5}]})
    sched = FaultScheduler(sc.faults, FaultTargets())
    sched.update(1.0, {})
    assert sched.applied == []


async def _recv(sock: socket.socket, timeout_s: float = 5.0) -> bytes | None:
    loop = asyncio.get_running_loop()
    try:
        return await asyncio.wait_for(loop.sock_recv(sock, 2048), timeout_s)
    except asyncio.TimeoutError:
        return None


async def test_relay_forwards_both_ways_and_cuts() -> None:
    a, b = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (a, b):
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
    relay = LinkRelay(a.getsockname(), b.getsockname(), seed=0)
    port_a, port_b = await relay.start()
    try:
        a.sendto(b"from-a", ("127.0.0.1", port_a))
        assert await _recv(b) == b"from-a"
        b.sendto(b"from-b", ("127.0.0.1", port_b))
        assert await _recv(a) == b"from-b"
        relay.cut = True
        a.sendto(b"lost", ("127.0.0.1", port_a))
        assert await _recv(b, 0.3) is None
        assert relay.stats.dropped == 1 and relay.stats.forwarded == 2
    finally:
        relay.close()
        a.close()
        b.close()


def test_experiment_ranking_is_seeded_and_matches_the_paper() -> None:
    first = run_approaches(iterations=2, seed=11)
    again = run_approaches(iterations=2, seed=11)
    assert [s.displacements_m for s in first] == [s.displacements_m for s in again]
    assert reproduces_paper(first), ranking(first)
    by_name = {s.approach: s for s in first}
    assert by_name["V-H"].max_overlap <= 0.55 < by_name["H-H"].max_overlap


def test_battery_drain_and_a_sinking_receiver_reach_their_vehicles() -> None:
    sc = parse_scenario(
        {
            "faults": [
                {
                    "kind": "battery_drain",
                    "target": "receiver",
                    "to_percent": 4.0,
                    "rate_percent_s": 20.0,
                    "when": {"on_phase": "lock", "after_s": 1.0},
                },
                {
                    "kind": "receiver_drift",
                    "down_m_s": 0.3,
                    "when": {"at_s": 1.0},
                    "duration_s": 2.0,
                },
            ]
        }
    )
    ebs, rec = _Vehicle(), _Vehicle()
    both = {"ebs": ebs, "receiver": rec}
    sched = FaultScheduler(sc.faults, FaultTargets(vehicles=both, batteries=both))
    sched.update(2.0, {})
    assert rec.drain is None and ebs.drain is None
    # The reported height walks up by v*t, so the holding receiver really sinks.
    assert rec.glitch == pytest.approx([0.0, 0.0, -0.3])
    sched.update(3.5, {"lock": 2.0})
    assert rec.drain == (4.0, 20.0) and ebs.drain is None
    assert rec.glitch == pytest.approx([0.0, 0.0, 0.0])  # the drift ended
    assert not sched.pending()  # a drain has nothing to undo

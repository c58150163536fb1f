"""The scenario's fault schedule, applied to the running simulation.

Each fault starts at a time (seconds since the run started) or ``after_s`` after a mission phase
is first entered (any ``phase.entered`` event in either app's flight log), lasts ``duration_s``
(or to the end), and is undone when it ends. The targets are small interfaces, so the scheduler
runs without the processes in tests.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from aerobridge.log import get_logger
from aerobridge.sim import scenario as sc

_log = get_logger("sim.faults")


class FaultVehicle(Protocol):
    def set_link_up(self, up: bool) -> None: ...
    def gps_glitch(self, offset_ned_m: Any) -> None: ...


class FaultBattery(Protocol):
    """A vehicle's flight pack: the simulated vehicle's, or PX4 SITL's battery simulator."""

    def battery_drain(self, to_percent: float, rate_percent_s: float) -> None: ...


class FaultApps(Protocol):
    def kill(self, name: str) -> None: ...
    def restart(self, name: str) -> None: ...


class FaultBoard(Protocol):
    def inject(self, name: str) -> None: ...
    def clear_fault(self, name: str) -> None: ...


@dataclass
class FaultTargets:
    """What faults act on; a missing target (external vehicles) skips its faults with a warning."""

    apps: FaultApps | None = None  # the applications' processes
    camera: Any | None = None  # CameraFaults
    relay: Any | None = None  # LinkRelay
    world: Any | None = None  # World
    vehicles: Mapping[str, FaultVehicle] = field(default_factory=dict)
    batteries: Mapping[str, FaultBattery] = field(default_factory=dict)
    boards: Mapping[str, FaultBoard] = field(default_factory=dict)
    base_packet_loss: float = 0.0


@dataclass
class _Slot:
    fault: sc.Fault
    start_s: float | None = None
    active: bool = False
    done: bool = False


def _wind_vec(speed: float, from_deg: float) -> np.ndarray:
    to = math.radians(from_deg + 180.0)
    return np.array([speed * math.cos(to), speed * math.sin(to), 0.0])


class FaultScheduler:
    def __init__(
        self,
        faults: tuple[sc.Fault, ...],
        targets: FaultTargets,
        on_event: Callable[[str, dict[str, Any]], None] | None = None,
    ) -> None:
        self.targets = targets
        self.slots = [_Slot(f) for f in faults]
        self.on_event = on_event
        self.applied: list[tuple[float, str, str]] = []  # (t, kind, "start"/"end")

    def update(self, t_s: float, phases_entered: Mapping[str, float]) -> None:
        """Start and end faults due at run time ``t_s``; ``phases_entered`` maps a phase name to
        the run time it was first entered."""
        for slot in self.slots:
            if slot.done:
                continue
            when = slot.fault.when
            if slot.start_s is None:
                if when.at_s is not None:
                    slot.start_s = when.at_s
                elif when.on_phase is not None and when.on_phase in phases_entered:
                    slot.start_s = phases_entered[when.on_phase] + when.after_s
            if slot.start_s is None:
                continue
            if not slot.active and t_s >= slot.start_s:
                slot.active = True
                self._apply(slot.fault, True, 0.0)
            duration = slot.fault.duration_s
            if slot.active:
                if duration is not None and t_s >= slot.start_s + duration:
                    slot.active, slot.done = False, True
                    self._apply(slot.fault, False, duration)
                elif isinstance(slot.fault, sc.ReceiverDrift):
                    self._apply(slot.fault, True, t_s - slot.start_s)

    def pending(self) -> bool:
        """A fault still to come or still on, of those due at a time (a phase that never comes
        holds nothing up): the run is not over before its faults have had their turn."""
        for slot in self.slots:
            if slot.done:
                continue
            if slot.active and slot.fault.duration_s is not None:
                return True
            if not slot.active and slot.fault.when.at_s is not None:
                return True
        return False

    def _note(self, kind: str, state: str, **fields: Any) -> None:
        _log.info("sim.fault." + state, kind=kind, **fields)
        if self.on_event is not None:
            self.on_event("world.fault." + state, {"kind": kind, **fields})

    def _apply(self, f: sc.Fault, on: bool, elapsed_s: float) -> None:
        tg = self.targets
        state = "start" if on else "end"
        ok = True
        if isinstance(f, sc.MarkerOcclusion) and tg.camera is not None:
            tg.camera.occlusion_fraction = f.fraction if on else 0.0
        elif isinstance(f, sc.CameraDrop) and tg.camera is not None:
            tg.camera.dropped = on
        elif isinstance(f, sc.CameraLatency) and tg.camera is not None:
            tg.camera.extra_latency_s = f.latency_ms / 1000.0 if on else 0.0
        elif isinstance(f, sc.LinkLoss) and tg.relay is not None:
            tg.relay.cut = on
        elif isinstance(f, sc.LinkPacketLoss) and tg.relay is not None:
            tg.relay.packet_loss = f.rate if on else tg.base_packet_loss
        elif isinstance(f, sc.Gust) and tg.world is not None:
            tg.world.extra_wind_ned_m_s = (
                _wind_vec(f.speed_m_s, f.from_direction_deg) if on else np.zeros(3)
            )
        elif isinstance(f, sc.LinkAttack) and tg.relay is not None:
            side = "a" if f.target == "ebs" else "b"  # the relay's a is the EBS
            if on:
                tg.relay.start_attack(side, f.rate_hz)
            else:
                tg.relay.stop_attack(side)
        elif isinstance(f, sc.GpsGlitch) and f.target in tg.vehicles:
            offset = np.array([f.offset_north_m, f.offset_east_m, f.offset_down_m])
            tg.vehicles[f.target].gps_glitch(offset if on else np.zeros(3))
        elif isinstance(f, sc.VehicleLinkDrop) and f.target in tg.vehicles:
            tg.vehicles[f.target].set_link_up(not on)
        elif isinstance(f, sc.PayloadFault) and f.target in tg.boards:
            board = tg.boards[f.target]
            if on:
                board.inject(f.fault)
            else:
                board.clear_fault(f.fault)
        elif isinstance(f, sc.AppKill) and tg.apps is not None:
            if on:
                tg.apps.kill(f.target)
            else:
                tg.apps.restart(f.target)
        elif isinstance(f, sc.BatteryDrain) and f.target in tg.batteries:
            if not on:
                return  # a drained pack stays drained: nothing to undo, no end event
            tg.batteries[f.target].battery_drain(f.to_percent, f.rate_percent_s)
        elif isinstance(f, sc.ReceiverDrift) and "receiver" in tg.vehicles:
            # A drifting position estimate makes the holding vehicle drift the other way for
            # real: the reported position walks by -v*t, so the true one walks by +v*t.
            if on:
                v = np.array([f.north_m_s, f.east_m_s, f.down_m_s])
                tg.vehicles["receiver"].gps_glitch(-v * elapsed_s)
                if elapsed_s > 0.0:
                    return  # a continuing drift: no new event per tick
            else:
                tg.vehicles["receiver"].gps_glitch(np.zeros(3))
        else:
            ok = False
        if ok:
            self.applied.append((elapsed_s, f.kind, state))
            self._note(f.kind, state)
        elif on:
            _log.warning("sim.fault.skipped", kind=f.kind, why="no target in this run")
            self._note(f.kind, "skipped")

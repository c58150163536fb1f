"""The simulated world: several vehicles in one air mass, with downwash between every pair.

``World`` steps every vehicle (``SimVehicle`` built with ``run_physics=False``) at a fixed rate:
one shared gust process (the drones are metres apart, so they feel the same gusts), the downwash
of each vehicle on every vehicle below it (``aerobridge.sim.downwash``), a seeded buffeting
process per vehicle, and scenario faults (extra gust, receiver drift). It records ground truth
(both true poses, their separation, the true lock error, keep-out entries) to its own JSON-lines
truth log, read back by the report and the ``--json`` summary like any flight log.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Protocol

import numpy as np

from aerobridge.geometry import HandoffSide, R_ned_body, handoff_pose, wrap_deg
from aerobridge.log import get_logger
from aerobridge.sim import dynamics as dyn
from aerobridge.sim.downwash import Airframe, DownwashEffect, DownwashParams, downwash_effect
from aerobridge.sim.dynamics import Vec3

if TYPE_CHECKING:
    from aerobridge.sim.world_battery import BatteryHandoff

_log = get_logger("sim.world")


class TruthLike(Protocol):
    @property
    def p_ned_m(self) -> Vec3: ...
    @property
    def v_ned_m_s(self) -> Vec3: ...
    @property
    def yaw_deg(self) -> float: ...
    @property
    def roll_deg(self) -> float: ...
    @property
    def pitch_deg(self) -> float: ...
    @property
    def in_air(self) -> bool: ...


class WorldVehicle(Protocol):
    """What the world needs of a vehicle: ``SimVehicle`` (run_physics=False) satisfies it."""

    def step(
        self,
        dt_s: float,
        wind_ned_m_s: Vec3 | None = None,
        accel_disturbance_ned_m_s2: Vec3 | None = None,
        thrust_scale: float = 1.0,
    ) -> None: ...

    @property
    def truth(self) -> TruthLike: ...


@dataclass(frozen=True)
class WorldParams:
    rate_hz: float = 100.0
    truth_rate_hz: float = 20.0
    mass_kg: float = 3.2
    buffet_correlation_s: float = 0.3
    keepout_radius_m: float = 0.40  # the missions' safety.keepout_radius_m default
    # The handoff geometry the lock error is measured against (the missions' defaults).
    handoff_side: HandoffSide = "back"
    vertical_separation_m: float = 0.5
    horizontal_separation_m: float = 0.5
    # The missions lock onto the board: the handoff pose is relative to the board centre, on
    # top of the receiver (the camera server renders it there too).
    board_offset_body_m: tuple[float, float, float] = (0.0, 0.0, -0.06)
    downwash: DownwashParams = field(default_factory=DownwashParams)


@dataclass(frozen=True)
class BodyPose:
    """A true pose in the world's NED."""

    p_ned_m: Vec3
    v_ned_m_s: Vec3
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    t_mono_s: float


@dataclass(frozen=True)
class TruthSample:
    t_sim_s: float
    poses: dict[str, BodyPose]
    separation_m: float | None
    horizontal_m: float | None
    vertical_m: float | None
    lock_error_m: float | None
    lock_yaw_error_deg: float | None
    in_keepout: bool
    receiver_thrust_scale: float
    overlap: float
    # The EBS slide's end against the receiver's mouth (None without a handoff model).
    junction: dict[str, float] | None = None
    junction_inside: bool | None = None


class TruthLog:
    """JSON lines, one ``world.truth`` event per sample, same envelope as the flight logs."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._fh: IO[str] = path.open("w", encoding="utf-8")

    def write(self, event: str, **fields: Any) -> None:
        if self._fh.closed:
            return
        record = {
            "event": event,
            "component": "sim.world",
            "level": "info",
            "t_mono_s": round(time.monotonic(), 6),
            "t_wall": datetime.now(timezone.utc).isoformat(timespec="microseconds"),
            **fields,
        }
        self._fh.write(json.dumps(record, separators=(",", ":"), default=_jsonable) + "\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


def _jsonable(obj: object) -> Any:
    tolist = getattr(obj, "tolist", None)
    if callable(tolist):
        return tolist()
    return str(obj)


def _mode_name(truth: object) -> str | None:
    """A vehicle's true flight mode as the truth log spells it (None: the truth has none)."""
    mode = getattr(truth, "mode", None)
    return None if mode is None else str(getattr(mode, "name", mode)).lower()


def _r3(v: Vec3) -> list[float]:
    return [round(float(x), 4) for x in v]


class World:
    """Vehicles by name (``ebs`` and ``receiver`` get the handoff truth), stepped together."""

    def __init__(
        self,
        vehicles: Mapping[str, WorldVehicle],
        wind: dyn.WindParams | None = None,
        seed: int = 0,
        params: WorldParams | None = None,
        truth_log: Path | None = None,
    ) -> None:
        self.vehicles = dict(vehicles)
        self.wind = wind or dyn.WindParams()
        self.params = params or WorldParams()
        rngs = np.random.SeedSequence(seed).spawn(1 + len(self.vehicles))
        self._rng_wind = np.random.default_rng(rngs[0])
        self._rng_buffet = {
            name: np.random.default_rng(r) for name, r in zip(self.vehicles, rngs[1:], strict=True)
        }
        self._buffet = {name: np.zeros(2) for name in self.vehicles}
        self._gust = dyn.GustState.calm()
        self.extra_wind_ned_m_s = np.zeros(3)  # scenario gusts
        self.drift_accel_ned_m_s2: dict[str, Vec3] = {}  # scenario drift, per vehicle
        self.t_sim_s = 0.0
        self._truth_log = TruthLog(truth_log) if truth_log is not None else None
        self._next_truth_s = 0.0
        self._in_keepout = False
        self.keepout_violations = 0
        self.min_separation_m: float | None = None
        self.last_effects: dict[str, DownwashEffect] = {}
        self.latest: TruthSample | None = None
        # The batteries on the slides (``world_battery.BatteryHandoff``), stepped with the world.
        self.handoff: BatteryHandoff | None = None

    # -- stepping ----------------------------------------------------------------------------

    def wind_now(self) -> Vec3:
        return dyn.wind_at(self._gust, self.wind) + self.extra_wind_ned_m_s

    def step(self, dt_s: float) -> None:
        """One physics step of every vehicle."""
        self._gust = dyn.step_gust(self._gust, self.wind, dt_s, self._rng_wind)
        wind = self.wind_now()
        truths = {name: v.truth for name, v in self.vehicles.items()}
        decay = math.exp(-dt_s / self.params.buffet_correlation_s)
        effects: dict[str, DownwashEffect] = {}
        for name, vehicle in self.vehicles.items():
            accel, thrust, eff = self._downwash_on(name, truths)
            effects[name] = eff
            rng = self._rng_buffet[name]
            unit = self._buffet[name] * decay + math.sqrt(
                1.0 - decay * decay
            ) * rng.standard_normal(2)
            self._buffet[name] = unit
            accel[:2] += eff.buffet_sigma_m_s2 * unit
            accel += self.drift_accel_ned_m_s2.get(name, np.zeros(3))
            if not truths[name].in_air:
                accel = np.zeros(3)
                thrust = 1.0
            vehicle.step(dt_s, wind, accel, thrust)
        self.last_effects = effects
        self.t_sim_s += dt_s
        if self.handoff is not None:
            ebs, rec = self.vehicles.get("ebs"), self.vehicles.get("receiver")
            self.handoff.step(
                dt_s, ebs.truth if ebs is not None else None, rec.truth if rec is not None else None
            )
        if self.t_sim_s + 1e-9 >= self._next_truth_s:
            self._next_truth_s = self.t_sim_s + 1.0 / self.params.truth_rate_hz
            self._record()

    def _downwash_on(
        self, name: str, truths: Mapping[str, TruthLike]
    ) -> tuple[Vec3, float, DownwashEffect]:
        me = truths[name]
        lower = Airframe(me.p_ned_m, me.yaw_deg, self.params.mass_kg)
        accel = np.zeros(3)
        thrust = 1.0
        strongest = DownwashEffect.none()
        buffet_sq = 0.0
        for other_name, other in truths.items():
            if other_name == name or not other.in_air:
                continue
            eff = downwash_effect(
                Airframe(other.p_ned_m, other.yaw_deg, self.params.mass_kg),
                lower,
                self.params.downwash,
            )
            accel += eff.accel_ned_m_s2
            thrust *= eff.thrust_scale
            buffet_sq += eff.buffet_sigma_m_s2**2
            if (
                eff.thrust_scale < strongest.thrust_scale
                or eff.overlap_fraction > strongest.overlap_fraction
            ):
                strongest = eff
        combined = DownwashEffect(
            thrust_scale=thrust,
            rotor_thrust_fraction=strongest.rotor_thrust_fraction,
            accel_ned_m_s2=accel.copy(),
            buffet_sigma_m_s2=math.sqrt(buffet_sq),
            overlap_fraction=strongest.overlap_fraction,
            mean_inflow_m_s=strongest.mean_inflow_m_s,
        )
        return accel, thrust, combined

    async def run(self, stop: asyncio.Event, time_scale: float = 1.0) -> None:
        """Step in (scaled) real time until ``stop`` is set; a busy host slows the world a little
        rather than bursting."""
        dt = 1.0 / self.params.rate_hz
        next_t = time.monotonic()
        while not stop.is_set():
            self.step(dt)
            next_t += dt / time_scale
            delay = next_t - time.monotonic()
            if delay < -0.2:
                next_t = time.monotonic()
                delay = 0.0
            await asyncio.sleep(max(0.0, delay))

    async def fast_forward(
        self, done: Callable[[], bool], max_sim_s: float, yield_every: int = 50
    ) -> bool:
        """Step as fast as the host allows until ``done()`` (True) or ``max_sim_s`` of simulated
        time (False). Only valid while nothing outside the world watches it in real time (before
        the apps start): every part stepped here runs on the world's simulated time."""
        dt = 1.0 / self.params.rate_hz
        t_end = self.t_sim_s + max_sim_s
        n = 0
        while not done():
            if self.t_sim_s >= t_end:
                return False
            self.step(dt)
            n += 1
            if n % yield_every == 0:
                await asyncio.sleep(0)  # let sockets and other tasks breathe
        return True

    # -- truth -------------------------------------------------------------------------------

    def poses(self) -> dict[str, BodyPose]:
        now = time.monotonic()
        out = {}
        for name, v in self.vehicles.items():
            t = v.truth
            out[name] = BodyPose(
                np.asarray(t.p_ned_m, dtype=np.float64).copy(),
                np.asarray(t.v_ned_m_s, dtype=np.float64).copy(),
                float(t.roll_deg),
                float(t.pitch_deg),
                float(t.yaw_deg),
                now,
            )
        return out

    def sample(self) -> TruthSample:
        poses = self.poses()
        ebs, rec = poses.get("ebs"), poses.get("receiver")
        sep = hor = ver = lock = lock_yaw = None
        in_keepout = False
        if ebs is not None and rec is not None:
            d = ebs.p_ned_m - rec.p_ned_m
            sep = float(np.linalg.norm(d))
            hor = float(math.hypot(d[0], d[1]))
            ver = float(-d[2])
            board = rec.p_ned_m + R_ned_body(rec.roll_deg, rec.pitch_deg, rec.yaw_deg) @ np.asarray(
                self.params.board_offset_body_m
            )
            target = handoff_pose(
                board,
                rec.yaw_deg,
                self.params.handoff_side,
                self.params.vertical_separation_m,
                self.params.horizontal_separation_m,
            )
            lock = float(np.linalg.norm(ebs.p_ned_m - target.p_ned_m))
            lock_yaw = wrap_deg(ebs.yaw_deg - target.yaw_deg)
            both_flying = all(self.vehicles[n].truth.in_air for n in ("ebs", "receiver"))
            # Hysteresis: buffeting at the column's edge is one entry, not many.
            radius = self.params.keepout_radius_m + (0.05 if self._in_keepout else 0.0)
            in_keepout = both_flying and hor < radius
        rec_eff = self.last_effects.get("receiver", DownwashEffect.none())
        junction: dict[str, float] | None = None
        inside: bool | None = None
        if self.handoff is not None and ebs is not None and rec is not None:
            err = self.handoff.junction(ebs, rec)
            junction = err.as_dict()
            inside = self.handoff.params.envelope.contains(err)
        return TruthSample(
            self.t_sim_s,
            poses,
            sep,
            hor,
            ver,
            lock,
            lock_yaw,
            in_keepout,
            rec_eff.thrust_scale,
            rec_eff.overlap_fraction,
            junction,
            inside,
        )

    def _record(self) -> None:
        s = self.sample()
        self.latest = s
        if s.separation_m is not None:
            both_flying = all(self.vehicles[n].truth.in_air for n in ("ebs", "receiver"))
            if both_flying:
                self.min_separation_m = (
                    s.separation_m
                    if self.min_separation_m is None
                    else min(self.min_separation_m, s.separation_m)
                )
        if s.in_keepout and not self._in_keepout:
            self.keepout_violations += 1
            _log.warning("sim.world.keepout.violation", horizontal_m=s.horizontal_m)
            if self._truth_log is not None:
                self._truth_log.write(
                    "world.keepout.violation",
                    t_sim_s=round(s.t_sim_s, 3),
                    horizontal_m=s.horizontal_m,
                )
        self._in_keepout = s.in_keepout
        if self._truth_log is None:
            return
        fields: dict[str, Any] = {"t_sim_s": round(s.t_sim_s, 3)}
        for name, pose in s.poses.items():
            fields[f"{name}_p_ned_m"] = _r3(pose.p_ned_m)
            fields[f"{name}_yaw_deg"] = round(pose.yaw_deg, 3)
            mode = _mode_name(self.vehicles[name].truth)
            if mode is not None:
                fields[f"{name}_mode"] = mode
        fields.update(
            separation_m=s.separation_m,
            horizontal_m=s.horizontal_m,
            vertical_m=s.vertical_m,
            lock_error_m=s.lock_error_m,
            lock_yaw_error_deg=s.lock_yaw_error_deg,
            keepout=s.in_keepout,
            keepout_radius_m=self.params.keepout_radius_m,
            receiver_thrust_scale=round(s.receiver_thrust_scale, 4),
            overlap=round(s.overlap, 3),
        )
        if s.junction is not None:
            fields.update(junction=s.junction, junction_inside=s.junction_inside)
        self._truth_log.write("world.truth", **fields)

    def vehicle_states(self) -> dict[str, dict[str, Any]]:
        """Each vehicle's true mode, in-air flag and position now (the run's end state, which
        the fault suite holds against what the apps said they left the vehicles in)."""
        out: dict[str, dict[str, Any]] = {}
        poses = self.poses()
        for name, v in self.vehicles.items():
            pose = poses.get(name)
            out[name] = {
                "mode": _mode_name(v.truth),
                "in_air": bool(v.truth.in_air),
                "p_ned_m": None if pose is None else _r3(pose.p_ned_m),
            }
        return out

    def log_event(self, event: str, **fields: Any) -> None:
        """Write a world event (a fault applied, the run's end) to the truth log."""
        if self._truth_log is not None:
            self._truth_log.write(event, t_sim_s=round(self.t_sim_s, 3), **fields)

    def close(self) -> None:
        if self._truth_log is not None:
            self._truth_log.close()

"""The simulated autopilot's MAVLink side: commands, parameters, setpoints, telemetry streams.

It answers what MAVSDK (and QGroundControl) send to a PX4: COMMAND_LONG/COMMAND_INT with
COMMAND_ACKs (duplicates from MAVSDK's retries get the first answer again, without re-running
the command), PARAM_REQUEST_READ/LIST and PARAM_SET with the PARAM_VALUE echo,
SET_POSITION_TARGET_LOCAL_NED, TIMESYNC, REQUEST_MESSAGE for HOME_POSITION and
AUTOPILOT_VERSION, SET_MESSAGE_INTERVAL. Unknown messages are logged at debug.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from aerobridge.geometry import GeoPoint
from aerobridge.log import get_logger
from aerobridge.sim import px4_telemetry as tm
from aerobridge.sim.dynamics import Vec3
from aerobridge.sim.px4_autopilot import (
    ACCEPTED,
    DENIED,
    IGNORE_ACC,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    ArmingInputs,
    Autopilot,
    OffboardSetpoint,
)
from aerobridge.sim.px4_link import Address, MavlinkUdpEndpoint
from aerobridge.sim.px4_modes import Px4Mode
from aerobridge.sim.px4_params import ParamStore, decode_value, encode_value

# MAV_CMD ids the server handles.
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_DO_CHANGE_SPEED = 178
CMD_DO_SET_HOME = 179
CMD_DO_REPOSITION = 192
CMD_COMPONENT_ARM_DISARM = 400
CMD_GET_HOME_POSITION = 410
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
MSG_AUTOPILOT_VERSION = 148
MSG_HOME_POSITION = 242
FORCE_ARM_MAGIC = 21196.0
_DUPLICATE_WINDOW_S = 3.0
# Requests for a message are answered afresh each time: the copy may be what was lost.
_ALWAYS_RERUN = frozenset(
    {CMD_REQUEST_MESSAGE, CMD_GET_HOME_POSITION, CMD_REQUEST_AUTOPILOT_CAPABILITIES}
)
_FRAME_GLOBAL = 0
_FRAME_GLOBAL_RELATIVE_ALT = 3
_FRAME_GLOBAL_INT = 5
_FRAME_GLOBAL_RELATIVE_ALT_INT = 6


class VehicleHooks(Protocol):
    """What the server needs from the vehicle that owns it."""

    def sim_time_s(self) -> float: ...
    def snapshot(self) -> tm.Snapshot: ...
    def home_report(self) -> tuple[GeoPoint, Vec3] | None: ...
    def arming_inputs(self) -> ArmingInputs: ...
    def world_ned_from_geo(self, point: GeoPoint) -> Vec3: ...
    def home_alt_amsl_m(self) -> float: ...
    def on_armed(self) -> None: ...
    def set_home_geo(self, point: GeoPoint | None) -> None: ...


@dataclass
class _Command:
    command: int
    params: tuple[float, ...]
    sender: Address
    src_sys: int
    src_comp: int
    frame: int = 0


def _nan_to_none(x: float) -> float | None:
    return None if math.isnan(x) else x


class Px4Server:
    """Dispatches received MAVLink to the autopilot and streams telemetry on each tick."""

    def __init__(
        self,
        endpoint: MavlinkUdpEndpoint,
        autopilot: Autopilot,
        params: ParamStore,
        hooks: VehicleHooks,
        uid: int,
    ) -> None:
        self._log = get_logger("sim.vehicle")
        self.endpoint = endpoint
        self.autopilot = autopilot
        self.params = params
        self.hooks = hooks
        self.uid = uid
        self.schedule = tm.StreamSchedule()
        self._tick = 0
        self._answered: dict[tuple[int, int, int], tuple[tuple[float, ...], int, float]] = {}
        self._pending_offboard: _Command | None = None
        self.unknown_messages: dict[str, int] = {}
        self._after_ack: list[Callable[[], None]] = []
        self._text_id = 0

    @property
    def mav(self) -> Any:
        return self.endpoint.mav

    # -- outgoing ----------------------------------------------------------------------------

    def tick(self) -> None:
        """Called at ``tm.TICK_HZ``: resolve deferred commands, drain status texts, stream."""
        self._resolve_pending()
        while self.autopilot.status_texts:
            severity, text = self.autopilot.status_texts.pop(0)
            self._log.info("sim.vehicle.status_text", sysid=self.endpoint.sysid, text=text)
            self._send_text(severity, text)
        due = self.schedule.due(self._tick)
        self._tick += 1
        if not due:
            return
        snap = self.hooks.snapshot()
        for name in due:
            if not snap.gps_fix and name in ("GLOBAL_POSITION_INT", "ALTITUDE"):
                continue  # PX4 publishes no global position before the first fix
            self.endpoint.send(tm.BUILDERS[name](self.mav, snap))

    def _send_text(self, severity: int, text: str) -> None:
        """STATUSTEXT; a text over 50 bytes goes in chunks sharing an id (MAVLink 2), as PX4."""
        raw = text.encode()
        if len(raw) <= 50:
            self.endpoint.send(self.mav.statustext_encode(severity, raw))
            return
        self._text_id = self._text_id % 65535 + 1
        chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)]
        if len(chunks[-1]) == 50:
            chunks.append(b"")  # a full last chunk needs an empty terminator
        for seq, chunk in enumerate(chunks):
            self.endpoint.send(self.mav.statustext_encode(severity, chunk, self._text_id, seq))

    def send_home(self) -> bool:
        home = self.hooks.home_report()
        if home is None:
            return False
        geo, local = home
        self.endpoint.send(tm.home_position(self.mav, geo, local, int(time.monotonic() * 1e6)))
        return True

    def _send_home_quietly(self) -> None:
        self.send_home()

    def _ack(self, cmd: _Command, result: int) -> None:
        self.endpoint.send(
            self.mav.command_ack_encode(cmd.command, result, 0, 0, cmd.src_sys, cmd.src_comp)
        )
        self._log.debug("sim.vehicle.command.ack", command=cmd.command, result=result)

    def _resolve_pending(self) -> None:
        cmd = self._pending_offboard
        if cmd is None:
            return
        result = self.autopilot.poll_pending_offboard(self.hooks.sim_time_s())
        if result is not None:
            self._pending_offboard = None
            self._remember(cmd, result)
            self._ack(cmd, result)

    # -- incoming ----------------------------------------------------------------------------

    def on_message(self, msg: Any, sender: Address) -> None:
        kind = msg.get_type()
        handler = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_setpoint,
            "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_SET": self._on_param_set,
            "TIMESYNC": self._on_timesync,
            "PING": self._on_ping,
        }.get(kind)
        if handler is not None:
            if self._for_us(msg):
                handler(msg, sender)
            return
        if kind == "STATUSTEXT":
            # A companion's text for the GCS (MAVSDK send_status_text): PX4 forwards it.
            self.endpoint.forward(bytes(msg.get_msgbuf()), sender)
            return
        if kind not in ("HEARTBEAT", "SYSTEM_TIME"):
            self.unknown_messages[kind] = self.unknown_messages.get(kind, 0) + 1
            self._log.debug("sim.vehicle.message.unhandled", kind=kind, sysid=self.endpoint.sysid)

    def _for_us(self, msg: Any) -> bool:
        target = getattr(msg, "target_system", 0)
        return target in (0, self.endpoint.sysid)

    def _on_command_long(self, msg: Any, sender: Address) -> None:
        params = (
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            msg.param5,
            msg.param6,
            msg.param7,
        )
        cmd = _Command(msg.command, params, sender, msg.get_srcSystem(), msg.get_srcComponent())
        self._dispatch(cmd, msg.confirmation)

    def _on_command_int(self, msg: Any, sender: Address) -> None:
        params = (
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            msg.x * 1e-7,
            msg.y * 1e-7,
            msg.z,
        )
        cmd = _Command(
            msg.command, params, sender, msg.get_srcSystem(), msg.get_srcComponent(), msg.frame
        )
        # COMMAND_INT has no confirmation field; the commands it carries here are idempotent.
        self._dispatch(cmd, 0)

    def _remember(self, cmd: _Command, result: int) -> None:
        key = (cmd.src_sys, cmd.src_comp, cmd.command)
        self._answered[key] = (cmd.params, result, time.monotonic())

    def _dispatch(self, cmd: _Command, confirmation: int) -> None:
        key = (cmd.src_sys, cmd.src_comp, cmd.command)
        pending = self._pending_offboard
        if pending is not None and cmd.command == CMD_DO_SET_MODE:
            if _same_params(pending.params, cmd.params):
                return  # a retry while we wait for the stream: the answer comes once decided
            # Another mode was asked for meanwhile: the offboard request loses.
            self._pending_offboard = None
            self.autopilot.state.pending_offboard_since_s = None
            self._remember(pending, TEMPORARILY_REJECTED)
            self._ack(pending, TEMPORARILY_REJECTED)
        if confirmation > 0 and key in self._answered:
            params, result, t = self._answered[key]
            if (
                _same_params(params, cmd.params)
                and time.monotonic() - t < _DUPLICATE_WINDOW_S
                and cmd.command not in _ALWAYS_RERUN
            ):
                self._ack(cmd, result)  # MAVSDK retried because our ack was lost
                return
        outcome = self._execute(cmd)
        if outcome is None:
            self._pending_offboard = cmd
            return
        self._remember(cmd, outcome)
        self._ack(cmd, outcome)
        while self._after_ack:
            self._after_ack.pop(0)()

    def _execute(self, cmd: _Command) -> int | None:
        ap = self.autopilot
        t = self.hooks.sim_time_s()
        p = cmd.params
        c = cmd.command
        self._log.debug("sim.vehicle.command", command=c, params=p)
        if c == CMD_COMPONENT_ARM_DISARM:
            was_armed = ap.state.armed
            result = ap.arm(t, p[0] > 0.5, p[1] == FORCE_ARM_MAGIC, self.hooks.arming_inputs())
            if result == ACCEPTED and ap.state.armed and not was_armed:
                self.hooks.on_armed()
            return result
        if c == CMD_DO_SET_MODE:
            if not int(p[0]) & 1:
                return DENIED  # only custom (PX4) modes
            mode = Px4Mode.from_main_sub(int(p[1]), int(p[2]))
            if mode is None:
                return DENIED
            return ap.set_mode(t, mode)
        if c == CMD_NAV_TAKEOFF:
            alt_amsl = _nan_to_none(p[6])
            if alt_amsl is not None:
                self.params.set("MIS_TAKEOFF_ALT", alt_amsl - self.hooks.home_alt_amsl_m())
            return ap.takeoff(t)
        if c == CMD_NAV_LAND:
            return ap.land(t)
        if c == CMD_NAV_RETURN_TO_LAUNCH:
            return ap.set_mode(t, Px4Mode.RTL)
        if c == CMD_DO_REPOSITION:
            return self._reposition(cmd, t)
        if c == CMD_DO_CHANGE_SPEED:
            speed = _nan_to_none(p[1])
            if speed is not None and speed > 0:
                ap.cruise_speed_override_m_s = speed
            return ACCEPTED
        if c == CMD_DO_SET_HOME:
            if p[0] > 0.5:
                self.hooks.set_home_geo(None)
            else:
                self.hooks.set_home_geo(GeoPoint(p[4], p[5], p[6]))
            self.send_home()
            return ACCEPTED
        if c in (CMD_REQUEST_MESSAGE, CMD_GET_HOME_POSITION, CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msg_id = {
                CMD_GET_HOME_POSITION: MSG_HOME_POSITION,
                CMD_REQUEST_AUTOPILOT_CAPABILITIES: MSG_AUTOPILOT_VERSION,
            }.get(c, int(p[0]) if not math.isnan(p[0]) else -1)
            return self._request_message(cmd, msg_id)
        if c == CMD_SET_MESSAGE_INTERVAL:
            ok = self.schedule.set_interval(int(p[0]), p[1])
            return ACCEPTED if ok else UNSUPPORTED
        self._log.debug("sim.vehicle.command.unsupported", command=c)
        return UNSUPPORTED

    def _request_message(self, cmd: _Command, msg_id: int) -> int:
        # Ack first, as PX4 does; the message follows the ack.
        if msg_id == MSG_HOME_POSITION:
            if self.hooks.home_report() is None:
                return TEMPORARILY_REJECTED
            self._after_ack.append(self._send_home_quietly)
            return ACCEPTED
        if msg_id == MSG_AUTOPILOT_VERSION:
            self._after_ack.append(
                lambda: self.endpoint.send(tm.autopilot_version(self.mav, self.uid))
            )
            return ACCEPTED
        name = self.schedule.name_of(msg_id)
        if name is None:
            return UNSUPPORTED
        self._after_ack.append(
            lambda: self.endpoint.send(tm.BUILDERS[name](self.mav, self.hooks.snapshot()))
        )
        return ACCEPTED

    def _reposition(self, cmd: _Command, t: float) -> int:
        p = cmd.params
        lat, lon, alt = p[4], p[5], p[6]
        snap = self.hooks.snapshot()
        if math.isnan(lat) or math.isnan(lon) or (lat == 0.0 and lon == 0.0):
            lat, lon = snap.position.lat_deg, snap.position.lon_deg
        if math.isnan(alt):
            alt = snap.position.alt_amsl_m
        elif cmd.frame in (_FRAME_GLOBAL_RELATIVE_ALT, _FRAME_GLOBAL_RELATIVE_ALT_INT):
            alt = alt + self.hooks.home_alt_amsl_m()
        elif cmd.frame not in (_FRAME_GLOBAL, _FRAME_GLOBAL_INT):
            return UNSUPPORTED
        target = self.hooks.world_ned_from_geo(GeoPoint(lat, lon, alt))
        yaw = _nan_to_none(p[3])
        speed = _nan_to_none(p[0])
        yaw_deg = math.degrees(yaw) if yaw is not None else None
        return self.autopilot.reposition(t, target, yaw_deg, speed)

    def _on_setpoint(self, msg: Any, _sender: Address) -> None:
        self.autopilot.on_setpoint(setpoint_from_message(msg, self.hooks.sim_time_s()))

    # -- parameters --------------------------------------------------------------------------

    def _send_param(self, name: str) -> None:
        p = self.params.lookup(name)
        if p is None:
            return
        self.endpoint.send(
            self.mav.param_value_encode(
                name.encode(),
                encode_value(p),
                p.param_type,
                len(self.params),
                self.params.index_of(name),
            )
        )

    def _on_param_read(self, msg: Any, _sender: Address) -> None:
        if msg.param_index >= 0:
            p = self.params.by_index(msg.param_index)
            if p is not None:
                self._send_param(p.name)
            return
        name = _param_name(msg.param_id)
        if self.params.lookup(name) is None:
            self._log.debug("sim.vehicle.param.unknown", name=name)
            return
        self._send_param(name)

    def _on_param_list(self, _msg: Any, _sender: Address) -> None:
        for name in self.params.names():
            self._send_param(name)

    def _on_param_set(self, msg: Any, _sender: Address) -> None:
        name = _param_name(msg.param_id)
        p = self.params.lookup(name)
        if p is None:
            self._log.debug("sim.vehicle.param.unknown", name=name)
            return
        self.params.set(name, decode_value(msg.param_value, p.param_type))
        self._log.info("sim.vehicle.param.set", name=name, value=self.params.get(name))
        self._send_param(name)

    def _on_ping(self, msg: Any, _sender: Address) -> None:
        if msg.target_system == 0:  # a request (a reply would name its target)
            self.endpoint.send(
                self.mav.ping_encode(
                    msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                )
            )

    def _on_timesync(self, msg: Any, _sender: Address) -> None:
        if msg.tc1 == 0:
            now_ns = time.monotonic_ns()
            self.endpoint.send(self.mav.timesync_encode(now_ns, msg.ts1))


def _same_params(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    # Unset params are NaN, which never equals itself: compare them as equal here.
    return len(a) == len(b) and all(
        x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b, strict=True)
    )


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return str(raw).rstrip("\x00")


__all__ = ["TEMPORARILY_REJECTED", "Px4Server", "VehicleHooks"]


def setpoint_from_message(msg: Any, t_s: float) -> OffboardSetpoint:
    """SET_POSITION_TARGET_LOCAL_NED as PX4 reads it: a non-finite value (NaN, or an infinity
    off the link) is no setpoint for that field (PX4_ISFINITE). A NaN velocity beside a finite
    acceleration is the acceleration-only setpoint (``AccelerationNed``); without one, a NaN
    velocity stays what it was here before: zero."""
    sp = OffboardSetpoint(
        frame=msg.coordinate_frame,
        type_mask=msg.type_mask,
        p_ned_m=np.array([msg.x, msg.y, msg.z], dtype=np.float64),
        v_ned_m_s=np.array([msg.vx, msg.vy, msg.vz], dtype=np.float64),
        yaw_deg=math.degrees(msg.yaw),
        yaw_rate_deg_s=math.degrees(msg.yaw_rate),
        t_s=t_s,
        a_ned_m_s2=np.array([msg.afx, msg.afy, msg.afz], dtype=np.float64),
    )
    for field in (sp.p_ned_m, sp.v_ned_m_s, sp.a_ned_m_s2):
        field[~np.isfinite(field)] = np.nan
    accel_given = (sp.type_mask & IGNORE_ACC) != IGNORE_ACC and bool(
        np.isfinite(sp.a_ned_m_s2).any()
    )
    if not accel_given:
        sp.v_ned_m_s = np.nan_to_num(sp.v_ned_m_s)
    if not math.isfinite(sp.yaw_rate_deg_s):
        sp.yaw_rate_deg_s = 0.0
    return sp

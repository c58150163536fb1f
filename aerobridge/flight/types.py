"""Flight-layer value types: telemetry samples and setpoints, with units and frames in names."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Generic, TypeVar

T = TypeVar("T")


class FlightMode(str, enum.Enum):
    """PX4 flight modes as the flight layer reports them."""

    UNKNOWN = "unknown"
    READY = "ready"
    TAKEOFF = "takeoff"
    HOLD = "hold"
    MISSION = "mission"
    RETURN_TO_LAUNCH = "return_to_launch"
    LAND = "land"
    OFFBOARD = "offboard"
    POSCTL = "posctl"
    ALTCTL = "altctl"
    MANUAL = "manual"
    OTHER = "other"


@dataclass(frozen=True)
class Stamped(Generic[T]):
    """A telemetry value and the monotonic time (s) at which it was received."""

    value: T
    t_rx_s: float


@dataclass(frozen=True)
class Position:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_rel_m: float  # above home


@dataclass(frozen=True)
class VelocityNedMeas:
    north_m_s: float
    east_m_s: float
    down_m_s: float


@dataclass(frozen=True)
class Attitude:
    roll_deg: float
    pitch_deg: float
    yaw_deg: float  # heading, clockwise from north


@dataclass(frozen=True)
class Battery:
    voltage_v: float
    remaining_percent: float  # 0..100


@dataclass(frozen=True)
class VelocityBody:
    """Offboard setpoint in the body frame (FRD) with a yaw rate, as MAVSDK's VelocityBodyYawspeed."""

    forward_m_s: float = 0.0
    right_m_s: float = 0.0
    down_m_s: float = 0.0
    yawspeed_deg_s: float = 0.0


@dataclass(frozen=True)
class VelocityNed:
    """Offboard setpoint in local NED with an absolute yaw, as MAVSDK's VelocityNedYaw."""

    north_m_s: float = 0.0
    east_m_s: float = 0.0
    down_m_s: float = 0.0
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class AccelerationNed:
    """Offboard setpoint: an acceleration in local NED (gravity excluded: zero hovers) and an
    absolute yaw. PX4 flies it without its velocity loop: position and velocity go as NaN, which
    PX4's position controller leaves out (``PositionControl``: "setpoints which are NAN have no
    influence"), so the acceleration is the thrust's setpoint. The velocity estimate, whose error
    that loop would fly (0.3 m/s on SIH), then moves nothing; drag is not compensated
    (docs/flight.md "Acceleration setpoints")."""

    north_m_s2: float = 0.0
    east_m_s2: float = 0.0
    down_m_s2: float = 0.0
    yaw_deg: float = 0.0


Setpoint = VelocityBody | VelocityNed | AccelerationNed


@dataclass(frozen=True)
class Health:
    """The autopilot's pre-flight checks, as MAVSDK derives them from SYS_STATUS and HOME_POSITION."""

    global_position_ok: bool
    local_position_ok: bool
    home_position_ok: bool
    armable: bool


class StatusSeverity(enum.IntEnum):
    """MAVLink MAV_SEVERITY of a STATUSTEXT (0 = emergency ... 7 = debug)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class LandedState(str, enum.Enum):
    """MAVLink MAV_LANDED_STATE as PX4's land detector reports it (EXTENDED_SYS_STATE)."""

    UNKNOWN = "unknown"
    ON_GROUND = "on_ground"
    IN_AIR = "in_air"
    TAKING_OFF = "taking_off"
    LANDING = "landing"


@dataclass(frozen=True)
class StateChange:
    """One change of the vehicle's armed state, landed state, flight mode or link, as received.

    ``seq`` counts changes per vehicle from 1; ``old`` is None for the first value heard.
    """

    seq: int
    field: str  # "armed" | "landed_state" | "flight_mode" | "connected"
    old: object | None
    new: object
    t_rx_s: float


@dataclass(frozen=True)
class VehicleState:
    """The latest armed/landed/mode/link state with receive times (a cheap query)."""

    armed: Stamped[bool] | None
    landed_state: Stamped[LandedState] | None
    flight_mode: Stamped[FlightMode] | None
    connected: bool
    last_change_seq: int


@dataclass(frozen=True)
class AutopilotMessage:
    """A text from the autopilot: STATUSTEXT, or a PX4 event (MAVSDK's events plugin)."""

    text: str
    severity: StatusSeverity
    source: str  # "statustext" | "event"
    t_rx_s: float

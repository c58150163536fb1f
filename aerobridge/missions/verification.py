"""Request verification (pure): may the EBS serve this receiver now? None, or why not (a
``Reason`` carrying the ``RejectReason`` the receiver is sent)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from aerobridge.config.mission import VerificationConfig
from aerobridge.geometry import Vec3
from aerobridge.link.messages import RejectReason
from aerobridge.missions.ports import Reason


@dataclass(frozen=True)
class EbsCapacity:
    battery_percent: float
    p_now_ned_m: Vec3
    p_home_ned_m: Vec3
    batteries_free: int  # charged batteries in the magazine not yet promised to a receiver


def required_battery_percent(
    p_now_ned_m: Vec3, p_receiver_ned_m: Vec3, p_home_ned_m: Vec3, cfg: VerificationConfig
) -> float:
    """Round trip (here -> receiver -> home) at cruise speed, plus the handoff budget, plus the
    reserve."""
    out = math.dist(p_now_ned_m.tolist(), p_receiver_ned_m.tolist())
    back = math.dist(p_receiver_ned_m.tolist(), p_home_ned_m.tolist())
    minutes = (out + back) / cfg.cruise_speed_m_s / 60.0 + cfg.handoff_budget_min
    return minutes * cfg.consumption_percent_per_min + cfg.reserve_percent


def verify_request(
    sender_id: int,
    authenticated: bool,
    fleet_system_ids: list[int],
    p_receiver_ned_m: Vec3,
    wind_m_s: float,
    ebs: EbsCapacity,
    cfg: VerificationConfig,
) -> Reason | None:
    if not authenticated:
        return Reason("not signed with the fleet key", RejectReason.NOT_IN_FLEET)
    if sender_id not in fleet_system_ids:
        return Reason(f"system {sender_id} is not in the fleet", RejectReason.NOT_IN_FLEET)
    distance = math.hypot(
        float(p_receiver_ned_m[0] - ebs.p_home_ned_m[0]),
        float(p_receiver_ned_m[1] - ebs.p_home_ned_m[1]),
    )
    if distance > cfg.max_range_m:
        text = f"out of range: {distance:.0f} m > {cfg.max_range_m:.0f} m"
        return Reason(text, RejectReason.OUT_OF_RANGE)
    if ebs.batteries_free <= 0:
        return Reason("no charged battery left in the magazine", RejectReason.NO_BATTERY)
    need = required_battery_percent(ebs.p_now_ned_m, p_receiver_ned_m, ebs.p_home_ned_m, cfg)
    if ebs.battery_percent < need:
        text = f"EBS battery {ebs.battery_percent:.0f} % < {need:.0f} % needed"
        return Reason(text, RejectReason.EBS_BATTERY_LOW)
    if wind_m_s > cfg.max_wind_m_s:
        text = f"wind {wind_m_s:.1f} m/s > {cfg.max_wind_m_s:.1f} m/s"
        return Reason(text, RejectReason.WIND_TOO_STRONG)
    return None

"""Scenario files for the simulated handoff: versioned YAML documents validated by pydantic.

A scenario says where both drones start, the weather, the sensors' errors, what goes wrong and
when (a fault schedule keyed by time or by a mission phase being entered), and what the run is
expected to end in. ``scenario_json_schema()`` is the document's JSON schema
(``aerobridge sim scenario-schema``).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StringConstraints,
    ValidationError,
    field_validator,
    model_validator,
)

from aerobridge.config.mission import MissionConfig

if TYPE_CHECKING:
    from aerobridge.sim.camera_errors import CameraErrorSpec
    from aerobridge.sim.world_battery import HandoffPhysicsParams

SCENARIO_VERSION = 1


class ScenarioError(Exception):
    """A scenario file that cannot be used; the message names the file and the field."""


class _Doc(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class StartPose(_Doc):
    """Start on the ground at a local NED position (metres from the world origin), heading."""

    north_m: float = 0.0
    east_m: float = 0.0
    yaw_deg: float = Field(0.0, ge=-180.0, le=180.0)


ParamName = Annotated[str, StringConstraints(pattern=r"^[A-Z][A-Z0-9_]{0,15}$")]
ParamValue = Annotated[float, Field(allow_inf_nan=False)]


class VehiclesSpec(_Doc):
    ebs: StartPose = Field(default_factory=StartPose)
    receiver: StartPose = Field(default_factory=lambda: StartPose(north_m=20.0, yaw_deg=0.0))
    receiver_hover_altitude_m: float = Field(
        5.0, gt=1.0, le=50.0, description="Height above home where the receiver waits"
    )
    px4_params: dict[Literal["ebs", "receiver"], dict[ParamName, ParamValue]] = Field(
        default_factory=dict,
        description="PX4 parameters per vehicle on top of the run's own (e.g. "
        "{ebs: {COM_LOW_BAT_ACT: 3}}); the built-in autopilot knows only the ones it models",
    )


class WindSpec(_Doc):
    """Steady wind blowing FROM ``from_direction_deg`` (meteorological), plus gusts."""

    speed_m_s: float = Field(0.0, ge=0.0, le=20.0)
    from_direction_deg: float = Field(270.0, ge=0.0, lt=360.0)
    gust_sigma_m_s: float = Field(0.0, ge=0.0, le=10.0)
    gust_correlation_s: float = Field(2.0, gt=0.0)

    def steady_ned_m_s(self) -> tuple[float, float, float]:
        # Wind from the west (270) blows toward the east: +E.
        to = math.radians(self.from_direction_deg + 180.0)
        return (self.speed_m_s * math.cos(to), self.speed_m_s * math.sin(to), 0.0)


class GpsSpec(_Doc):
    sigma_horizontal_m: float = Field(0.7, ge=0.0, le=10.0)
    sigma_vertical_m: float = Field(1.0, ge=0.0, le=10.0)


Angle = Annotated[float, Field(ge=-20.0, le=20.0)]
Pixels = Annotated[float, Field(ge=-50.0, le=50.0)]


class CameraSpec(_Doc):
    """The EBS camera: rendering, delivery latency and degradation, and how the real camera
    differs from what the app believes (calibration, mount, capture time). An error left
    ``null`` is drawn per run from the documented distribution, seeded by the scenario's seed;
    the top-level ``ideal: true`` turns all of them off."""

    fps: float = Field(30.0, gt=0.0, le=120.0)
    latency_ms: float = Field(
        35.0, ge=0.0, le=2000.0, description="Capture to delivery; the frame's stamp says so"
    )
    noise_sigma: float = Field(2.0, ge=0.0, le=50.0)
    motion_blur: bool = True
    exposure_jitter: float = Field(0.1, ge=0.0, le=1.0, description="Std of log gain")
    glare_probability: float = Field(0.05, ge=0.0, le=1.0, description="Per frame")
    jpeg_quality: int | None = Field(None, ge=10, le=100)
    mount_error_deg: tuple[Angle, Angle, Angle] | None = Field(
        None,
        description="The real mount's misalignment [roll, pitch, yaw] from the configured one; "
        "null: uniform within +-1 deg per axis, per run",
    )
    focal_error_frac: float = Field(
        0.003,
        ge=0.0,
        le=0.1,
        description="1 sigma of the true focal length's relative error against the calibration "
        "(sources: docs/vision.md)",
    )
    principal_point_error_px: float = Field(
        2.0, ge=0.0, le=100.0, description="1 sigma per axis of the true principal point's error"
    )
    distortion_residual_px: float = Field(
        0.2,
        ge=0.0,
        le=20.0,
        description="RMS over the image of the true lens distortion minus the calibration's",
    )
    capture_latency_ms: float = Field(
        15.0,
        ge=-500.0,
        le=500.0,
        description="The frame's stamp minus the true exposure time (unknown to the app)",
    )
    capture_jitter_ms: float = Field(
        2.0, ge=0.0, le=100.0, description="Per-frame std of that stamp error"
    )
    rolling_shutter_ms: float = Field(
        0.0, ge=0.0, le=100.0, description="Readout time top to bottom row; 0: global shutter"
    )


class EnvelopeSpec(_Doc):
    """Capture envelope overrides (null: derived from the battery and the mouth, see
    ``aerobridge.sim.handoff_physics.CaptureEnvelope.derived``)."""

    gap_m: float | None = Field(None, ge=0.0, le=0.5)
    overlap_m: float | None = Field(None, ge=0.0, le=0.5)
    lateral_m: float | None = Field(None, ge=0.0, le=0.5)
    above_m: float | None = Field(None, ge=0.0, le=0.5)
    below_m: float | None = Field(None, ge=0.0, le=0.5)
    yaw_deg: float | None = Field(None, ge=0.0, le=90.0)


Metres = Annotated[float, Field(ge=-2.0, le=2.0)]


class HandoffSpec(_Doc):
    """The physical handoff: slide mounts, friction, capture envelope (defaults: derived from the
    paper's slides at the nominal handoff pose)."""

    friction: float = Field(0.30, ge=0.0, lt=1.0, description="Battery on the slides, kinetic")
    ebs_slide_root_body_m: tuple[Metres, Metres, Metres] | None = Field(
        None, description="EBS slide's root in the EBS body FRD; null: derived"
    )
    receiver_mouth_body_m: tuple[Metres, Metres, Metres] | None = Field(
        None, description="Receiver slide's mouth in the receiver body FRD; null: derived"
    )
    envelope: EnvelopeSpec = Field(default_factory=EnvelopeSpec)


class LinkSpec(_Doc):
    packet_loss: float = Field(0.0, ge=0.0, lt=1.0)
    latency_ms: float = Field(5.0, ge=0.0, le=2000.0)
    receiver_key: Literal["fleet", "forged"] = Field(
        "fleet",
        description='"forged": the receiver signs with a key of its own, not the fleet\'s (an '
        "impostor asking for a battery); the EBS must never take off for it",
    )


class InputsSpec(_Doc):
    """Bad files handed to the EBS app at start, as an integrator's mistake would: it must
    refuse them before it connects or arms (one ``error:`` line, exit 2)."""

    ebs_config: Literal["corrupt", "nonfinite"] | None = Field(
        None,
        description='"corrupt": the YAML cut off mid-document with bytes that are not text; '
        '"nonfinite": a limit of .nan (safety.keepout_radius_m)',
    )
    ebs_calibration: Literal["corrupt", "wrong_camera"] | None = Field(
        None,
        description='"corrupt": an OpenCV calibration file cut off mid-matrix; "wrong_camera": a '
        "valid calibration of another camera mode (640x480) than the one streaming",
    )


class Trigger(_Doc):
    """When a fault starts: at ``at_s`` after the world starts, or ``after_s`` after the first
    ``on_phase`` entry (an event ``phase.entered`` with that ``phase`` in either flight log)."""

    at_s: float | None = Field(None, ge=0.0)
    on_phase: str | None = None
    after_s: float = Field(0.0, ge=0.0)

    @model_validator(mode="after")
    def _one_way(self) -> Trigger:
        if (self.at_s is None) == (self.on_phase is None):
            raise ValueError("give exactly one of at_s or on_phase")
        return self


Target = Literal["ebs", "receiver"]


class _Fault(_Doc):
    when: Trigger
    duration_s: float | None = Field(None, gt=0.0, description="None: until the end of the run")


class MarkerOcclusion(_Fault):
    kind: Literal["marker_occlusion"]
    fraction: float = Field(1.0, gt=0.0, le=1.0, description="Share of the board hidden")


class CameraDrop(_Fault):
    kind: Literal["camera_drop"]


class CameraLatency(_Fault):
    kind: Literal["camera_latency"]
    latency_ms: float = Field(gt=0.0, le=5000.0)


class LinkLoss(_Fault):
    kind: Literal["link_loss"]


class LinkPacketLoss(_Fault):
    kind: Literal["link_packet_loss"]
    rate: float = Field(gt=0.0, le=1.0)


class GpsGlitch(_Fault):
    kind: Literal["gps_glitch"]
    target: Target = "ebs"
    offset_north_m: float = 0.0
    offset_east_m: float = 0.0
    offset_down_m: float = 0.0


class Gust(_Fault):
    kind: Literal["gust"]
    speed_m_s: float = Field(gt=0.0, le=30.0)
    from_direction_deg: float = Field(270.0, ge=0.0, lt=360.0)


class PayloadFault(_Fault):
    kind: Literal["payload_fault"]
    target: Target = "ebs"
    fault: str = Field(description="The sim payload board's fault name, e.g. slide_jam, no_ir")


class VehicleLinkDrop(_Fault):
    kind: Literal["vehicle_link_drop"]
    target: Target = "receiver"


class LinkAttack(_Fault):
    kind: Literal["link_attack"]
    target: Target = "ebs"
    rate_hz: float = Field(
        200.0,
        gt=0.0,
        le=5000.0,
        description="Attack datagrams a second into the target's link port, from its peer's "
        "address: garbage, unsigned, bad-signature and replayed frames in turn",
    )


class AppKill(_Fault):
    """The application killed (SIGKILL, as a crash) when the fault starts and started again,
    with the same config and data folder, when it ends (``duration_s``; none: for good)."""

    kind: Literal["app_kill"]
    target: Target = "ebs"


class ReceiverDrift(_Fault):
    kind: Literal["receiver_drift"]
    north_m_s: float = 0.0
    east_m_s: float = 0.0
    down_m_s: float = Field(0.0, description="Positive: the receiver sinks")


class BatteryDrain(_Fault):
    """The flight pack drains fast (a failing cell) down to ``to_percent``; the autopilot's
    battery failsafe acts per COM_LOW_BAT_ACT (``vehicles.px4_params``). On PX4 SITL:
    SIM_BAT_MIN_PCT and SIM_BAT_DRAIN."""

    kind: Literal["battery_drain"]
    target: Target = "ebs"
    to_percent: float = Field(ge=0.0, le=100.0)
    rate_percent_s: float = Field(10.0, gt=0.0, le=100.0)


Fault = Annotated[
    MarkerOcclusion
    | CameraDrop
    | CameraLatency
    | LinkLoss
    | LinkPacketLoss
    | GpsGlitch
    | Gust
    | PayloadFault
    | VehicleLinkDrop
    | LinkAttack
    | AppKill
    | ReceiverDrift
    | BatteryDrain,
    Field(discriminator="kind"),
]


class Expectation(_Doc):
    outcome: str | tuple[str, ...] = Field(
        "delivered",
        description='"delivered", or the abort\'s named safe state; a list when more than one '
        "safe ending is right (a long occlusion may re-acquire and deliver, or give up)",
    )
    max_wall_s: float | None = Field(None, gt=0.0)
    max_keepout_violations: int | None = Field(None, ge=0)
    ebs_takes_off: bool | None = Field(
        None,
        description="false: the EBS must stay on the ground the whole run (a forged or replayed "
        "request); null: either",
    )
    ebs_refuses_start: bool = Field(
        False,
        description="true: the EBS app must exit 2 at start with one error line and no "
        "traceback (a bad file in ``inputs``)",
    )

    def outcomes(self) -> tuple[str, ...]:
        return (self.outcome,) if isinstance(self.outcome, str) else self.outcome

    def accepts(self, outcome: str) -> bool:
        return outcome in self.outcomes()


class Scenario(_Doc):
    version: Literal[1] = Field(1, description="Scenario document version")
    name: str = "nominal"
    description: str = ""
    tags: tuple[str, ...] = Field(
        (), description="Suite tags (``aerobridge sim suite --tag ci`` runs the tagged ones)"
    )
    seed: int = Field(0, ge=0)
    ideal: bool = Field(
        False,
        description="Perfect sensors for comparison: no vehicle estimator errors, the camera "
        "exactly as calibrated and mounted with exact capture times (GPS error stays)",
    )
    timeout_s: float = Field(300.0, gt=0.0, description="Wall-clock limit of the whole run")
    receiver_distance_m: float | None = Field(
        None, gt=0.0, description="Override: receiver this far north of the EBS start"
    )
    vehicles: VehiclesSpec = Field(default_factory=VehiclesSpec)
    wind: WindSpec = Field(default_factory=WindSpec)
    gps: GpsSpec = Field(default_factory=GpsSpec)
    camera: CameraSpec = Field(default_factory=CameraSpec)
    link: LinkSpec = Field(default_factory=LinkSpec)
    handoff: HandoffSpec = Field(default_factory=HandoffSpec)
    inputs: InputsSpec = Field(default_factory=InputsSpec)
    faults: tuple[Fault, ...] = ()
    expect: Expectation = Field(default_factory=Expectation)
    ebs_mission: dict[str, Any] = Field(
        default_factory=dict,
        description="The EBS app's `mission:` settings on top of its defaults, as in its config "
        "file (e.g. `{hold_accel: {enabled: true}}`); checked against the config schema here",
    )

    @field_validator("ebs_mission")
    @classmethod
    def _a_valid_mission_section(cls, v: dict[str, Any]) -> dict[str, Any]:
        if "system_id" in v:
            raise ValueError("the system id is the world's to give")
        MissionConfig.model_validate(v)
        return v

    def autopilot_params(self) -> dict[str, dict[str, float]]:
        """Fresh parameters per vehicle, on top of the autopilot's defaults: the receiver takes
        off to its hover altitude, then ``vehicles.px4_params``. RTL_RETURN_ALT stays PX4's
        default (30 m): the EBS's return is a real PX4 return."""
        out: dict[str, dict[str, float]] = {
            "ebs": {},
            "receiver": {"MIS_TAKEOFF_ALT": self.vehicles.receiver_hover_altitude_m},
        }
        for name, params in self.vehicles.px4_params.items():
            out[name].update(params)
        return out

    def receiver_start(self) -> StartPose:
        if self.receiver_distance_m is None:
            return self.vehicles.receiver
        ebs = self.vehicles.ebs
        return StartPose(
            north_m=ebs.north_m + self.receiver_distance_m,
            east_m=ebs.east_m,
            yaw_deg=self.vehicles.receiver.yaw_deg,
        )


def scenario_json_schema() -> dict[str, Any]:
    return Scenario.model_json_schema()


def parse_scenario(data: Any, source: str = "<scenario>") -> Scenario:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: top level must be a mapping, got {type(data).__name__}")
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        lines = [f"{source}: invalid scenario ({err.error_count()} error(s))"]
        for e in err.errors():
            field = ".".join(str(p) for p in e["loc"]) or "<root>"
            lines.append(f"  {field}: {e['msg']}")
        raise ScenarioError("\n".join(lines)) from err


def load_scenario(path: Path) -> Scenario:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read: {err.strerror or err}") from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ScenarioError(f"{path}: not valid YAML: {err}") from err
    return parse_scenario(data, str(path))


def with_overrides(
    scenario: Scenario,
    seed: int | None = None,
    wind_m_s: float | None = None,
    gust_m_s: float | None = None,
    receiver_distance_m: float | None = None,
    ideal: bool | None = None,
) -> Scenario:
    """The scenario with command-line overrides applied (None leaves a field as it is)."""
    update: dict[str, Any] = {}
    if seed is not None:
        update["seed"] = seed
    if ideal is not None:
        update["ideal"] = ideal
    if receiver_distance_m is not None:
        update["receiver_distance_m"] = receiver_distance_m
    wind: dict[str, Any] = {}
    if wind_m_s is not None:
        wind["speed_m_s"] = wind_m_s
    if gust_m_s is not None:
        wind["gust_sigma_m_s"] = gust_m_s
    if wind:
        update["wind"] = scenario.wind.model_copy(update=wind)
    # Re-validate so the overrides meet the same bounds as the file.
    return Scenario.model_validate({**scenario.model_dump(), **_dumped(update)})


def _dumped(update: dict[str, Any]) -> dict[str, Any]:
    return {k: (v.model_dump() if isinstance(v, BaseModel) else v) for k, v in update.items()}


# --- what the parts of the world get ----------------------------------------------------------


def camera_error_spec(scenario: Scenario) -> CameraErrorSpec:
    """How the run's true camera differs from the app's files: the scenario's distributions
    (``aerobridge.sim.camera_errors``; the camera server draws from them, seeded by the run's
    seed); ``ideal`` turns them off."""
    from aerobridge.sim.camera_errors import IDEAL, CameraErrorSpec

    if scenario.ideal:
        return IDEAL
    cam = scenario.camera
    return CameraErrorSpec(
        mount_error_deg=cam.mount_error_deg,
        focal_error_frac=cam.focal_error_frac,
        principal_point_error_px=cam.principal_point_error_px,
        distortion_residual=cam.distortion_residual_px,
        latency_s=cam.capture_latency_ms / 1000.0,
        jitter_s=cam.capture_jitter_ms / 1000.0,
        rolling_shutter_s=cam.rolling_shutter_ms / 1000.0,
    )


def handoff_physics_params(scenario: Scenario) -> HandoffPhysicsParams:
    """The slide geometry and capture envelope of the run (derived defaults, scenario overrides)."""
    from aerobridge.sim import handoff_physics as hp
    from aerobridge.sim.world_battery import HandoffPhysicsParams

    spec = scenario.handoff
    geom = hp.nominal_geometry(friction=spec.friction)
    changes: dict[str, Any] = {}
    if spec.ebs_slide_root_body_m is not None:
        changes["ebs_root_body_m"] = tuple(float(x) for x in spec.ebs_slide_root_body_m)
    if spec.receiver_mouth_body_m is not None:
        changes["receiver_mouth_body_m"] = tuple(float(x) for x in spec.receiver_mouth_body_m)
    if changes:
        geom = replace(geom, **changes)
    env = hp.CaptureEnvelope.derived()
    overrides = {k: v for k, v in spec.envelope.model_dump().items() if v is not None}
    if overrides:
        env = replace(env, **overrides)
    return HandoffPhysicsParams(geometry=geom, envelope=env)

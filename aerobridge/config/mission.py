"""Mission settings: handoff geometry, tolerances, control gains, safety limits, timeouts.

Every default a user would tune lives here, with its unit in the field name. The lock tolerance
defaults are the paper's (position within 2 cm, yaw within 2 deg, held for 0.5 s) or tighter.
The plausibility bounds of every field are listed in ``MissionConfig``'s docstring (the schema).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from aerobridge.config.base import Section

HandoffSideName = Literal["back", "front", "left", "right"]


class HandoffGeometryConfig(Section):
    side: HandoffSideName = Field("back", description="Receiver side the EBS serves from")
    vertical_separation_m: float = Field(
        0.5, gt=0, le=5, description="EBS above receiver at handoff"
    )
    horizontal_separation_m: float = Field(
        0.5,
        gt=0,
        le=5,
        description="EBS across from receiver at handoff (45 deg, ~50 % rotor overlap)",
    )
    standoff_distance_m: float = Field(
        2.5,
        gt=0,
        le=50,
        description="V-H approach standoff, at least: the transit ends this far out, or outside "
        "the keep-out inflated by both drones' GPS uncertainty if that is further "
        "(search.coverage_sigma)",
    )
    glide_end_distance_m: float = Field(
        0.8,
        gt=0,
        le=5,
        description="Once the board is seen the EBS closes in along the camera's line of sight "
        "(45 deg down) to this far out and as high above the receiver, then down to the handoff "
        "height (V) and in (H): at 0.8 m out and 0.5 m above, the board is still 32 deg below the "
        "horizon, inside the camera's view",
    )


class SafetyConfig(Section):
    keepout_radius_m: float = Field(
        0.40,
        gt=0,
        le=5,
        description="Horizontal radius of the column over (and under) the receiver the EBS never "
        "enters; must be less than the handoff horizontal separation",
    )
    keepout_margin_m: float = Field(
        0.05, ge=0, le=5, description="Planner clearance beyond the radius"
    )
    wander_sigmas: float = Field(
        4.0,
        ge=0,
        le=20,
        description="At the handoff pose the EBS keeps this many standard deviations of its "
        "measured wander (its distance to the receiver's axis) clear of the keep-out: while the "
        "hold wanders more than (handoff separation - keep-out radius) / this, it holds further "
        "out and does not call the lock (control/wander.py). 0: always the handoff pose",
    )
    max_wander_extra_m: float = Field(
        0.3, ge=0, le=2, description="Held out from the handoff pose by at most this"
    )
    keepout_lookahead_s: float = Field(
        0.5,
        ge=0.001,
        le=10,
        description="A setpoint is refused if it would reach the keep-out in this time",
    )
    near_radius_m: float = Field(
        3.0, gt=0, le=100, description="Inside this distance speeds are capped"
    )
    near_speed_m_s: float = Field(
        0.5, gt=0, le=20, description="Horizontal speed cap near the receiver"
    )
    near_vertical_speed_m_s: float = Field(
        0.3, gt=0, le=20, description="Vertical cap near the receiver"
    )
    hold_speed_m_s: float = Field(
        0.5,
        gt=0,
        le=20,
        description="Holding the handoff pose: the horizontal cap on the motion relative to the "
        "receiver instead of near_speed_m_s (the keep-out still applies). In 4 m/s wind with "
        "1 m/s gusts the hold at 0.5 m/s lost the receiver by metres in scripts/bench_lock.py and "
        "2 m/s (lock_gains 2 m/s, 6 m/s^2) kept it within 20 cm mean, but in the full simulated "
        "handoff (windy_4mps) that authority took the EBS into the keep-out column (0.46 m): "
        "kept at the approach's value until that is understood (docs/control.md)",
    )
    hold_vertical_speed_m_s: float = Field(
        0.3, gt=0, le=20, description="Holding the handoff pose: the vertical cap likewise"
    )
    vision_stale_s: float = Field(
        0.3,
        ge=0.001,
        le=10,
        description="No accepted vision pose for this long -> the law's command is dropped: near "
        "the receiver a slow retreat out and up (the measured drift cancelled), else zero",
    )
    lock_lost_abort_s: float = Field(
        2.0,
        ge=0.001,
        le=60,
        description="No accepted vision pose for this long while locked -> abort",
    )
    battery_abort_percent: float = Field(
        25.0, ge=0, le=100, description="In the air below this -> abort and return"
    )
    altitude_floor_m: float = Field(
        2.0,
        ge=0,
        le=500,
        description="Offboard setpoints never take the EBS lower than this above home (a "
        "receiver estimate that is metres off, or a GPS height error, must not fly it into the "
        "ground)",
    )
    guard_radius_m: float = Field(
        1.0,
        gt=0,
        le=20,
        description="Within this horizontal distance of the receiver the EBS keeps "
        "min_above_receiver_m above it",
    )
    min_above_receiver_m: float = Field(
        0.3,
        gt=0,
        le=5,
        description="Near the receiver, never lower than this above it (counting the measured "
        "drift); must be less than handoff.vertical_separation_m",
    )
    stale_retreat_m_s: float = Field(
        0.15,
        gt=0,
        le=2,
        description="Vision stale near the receiver: move out at this (and up at 0.1 m/s), the "
        "measured drift cancelled, instead of a zero setpoint",
    )

    @property
    def column_m(self) -> float:
        """The column the planners keep round the receiver's estimated axis: the keep-out radius
        plus the planner's margin (what the world checks is the bare radius)."""
        return self.keepout_radius_m + self.keepout_margin_m


class LockGainsConfig(Section):
    """Body-velocity lock law: v = v_receiver + kp * error + kv * (v_receiver - v_ebs) +
    ki * integral(error), saturated and rate limited (``aerobridge.control.lock``); kv and ki
    only while holding the handoff pose."""

    kp_position_1_s: float = Field(8.0, gt=0, le=100)
    kp_yaw_1_s: float = Field(1.5, gt=0, le=100)
    # PX4 flies on its EKF's velocity, which on SIH is 0.36 m/s RMS off the truth (bench_vehicle):
    # the lock needs authority beyond that bias and beyond the receiver's own wander, or it
    # saturates and never closes (scripts/bench_lock.py: 0.5 m/s, 1.5 m/s^2 -> 37 cm mean in
    # calm air on the PX4-like vehicle; 1.0 m/s, 0.6 m/s, 3 m/s^2 -> 5 cm). The safety
    # envelope's hold caps (``safety.hold_speed_m_s``) apply on top.
    max_horizontal_speed_m_s: float = Field(1.0, gt=0, le=20)
    max_vertical_speed_m_s: float = Field(0.6, gt=0, le=20)
    max_yaw_rate_deg_s: float = Field(30.0, gt=0, le=360)
    max_accel_m_s2: float = Field(3.0, gt=0, le=20, description="Setpoint rate limit")
    max_yaw_accel_deg_s2: float = Field(90.0, gt=0, le=3600)
    kv_velocity: float = Field(
        3.0,
        ge=0,
        le=100,
        description="Holding the handoff pose: relative-velocity feedback that compensates the "
        "autopilot's velocity lag, so the EBS keeps up with a receiver whose GPS hold wanders "
        "by centimetres per second; 0: plain P plus feed-forward",
    )
    ki_position_1_s2: float = Field(
        4.0,
        ge=0,
        le=100,
        description="Holding the handoff pose: integral of the position error (wind and gusts "
        "otherwise leave the EBS a few cm downwind); 0: off",
    )
    max_integral_m_s: float = Field(0.3, gt=0, le=20, description="The integral term's speed cap")
    integral_radius_m: float = Field(
        0.1, gt=0, le=5, description="Integrate only this close to the handoff pose (no wind-up)"
    )
    junction_trim_tau_s: float = Field(
        1.0,
        ge=0,
        le=30,
        description="Holding the handoff pose: the part of the camera-measured slide-end junction "
        "that the drones' tilts make (a common lean into the wind moves it by 0.7 m x the tilt), "
        "low-passed with this time constant and taken off the target, so the slide end rather "
        "than the body origin meets the mouth (docs/control.md 'junction'); 0: off",
    )
    max_junction_trim_m: float = Field(
        0.08,
        gt=0,
        le=1,
        description="The junction trim's target offset, at most (3-D; 0.08 m answers a 6 deg "
        "lean, and keeps the target well outside the keep-out)",
    )
    feedforward_tau_s: float = Field(
        0.0,
        ge=0,
        le=10,
        description="Holding the handoff pose: time constant of a low-pass on the receiver "
        "velocity feed-forward (less command jitter, less tilt); 0: off",
    )
    accel_feedforward_s: float = Field(
        0.0,
        ge=0,
        le=5,
        description="Holding the handoff pose: the receiver's acceleration (the velocity "
        "feed-forward differentiated) times this is added to the command, a lead for PX4's "
        "velocity lag (bench_lock: 10-40 % less body error on PX4-like vehicles; in the "
        "simulated handoff and the fakes it made the slide ends less steady, so off); 0: off",
    )
    accel_feedforward_tau_s: float = Field(
        0.2, gt=0, le=10, description="Low-pass of that acceleration (a differentiated velocity)"
    )


class HoldAccelConfig(Section):
    """Holding the handoff pose on fresh vision: fly acceleration setpoints instead of velocity
    ones (``aerobridge/control/accel_loop.py``). The lock law and the safety envelope still
    shape a velocity (outer gain ``kp_position_1_s``, no ``kv_velocity`` lag compensation, no
    position integral: there is no PX4 velocity lag to compensate); a PI loop on the velocity
    relative to the receiver turns it into PX4's acceleration setpoint, which PX4 flies without
    its EKF-velocity loop. Every other moment (approach, go-round, a stale board, any envelope
    action but pass/limited) flies velocity setpoints as before."""

    enabled: bool = Field(
        False, description="Fly the hold on acceleration setpoints (docs/control.md)"
    )
    # Chosen on PX4 SITL (docs/control.md "The hold on acceleration setpoints"): an inner
    # gain of 6 /s, best on the simulated vehicle, oscillated at 0.8-1.5 Hz on PX4 (whose
    # thrust lags more than the simulator's); 4 /s did not. Vertically half as stiff: the
    # vertical telemetry is late (0.8 s 10-90 % on SIH).
    kp_position_1_s: float = Field(
        1.6, gt=0, le=100, description="Outer loop: velocity per metre of position error"
    )
    kv_1_s: float = Field(
        4.0, gt=0, le=100, description="Inner loop: acceleration per m/s of velocity error"
    )
    ki_1_s2: float = Field(
        4.0, ge=0, le=100, description="Inner loop's integral (drag in wind, thrust errors)"
    )
    kv_vertical_1_s: float = Field(3.0, gt=0, le=100, description="Inner loop, vertically")
    ki_vertical_1_s2: float = Field(3.0, ge=0, le=100, description="Its integral, vertically")
    max_horizontal_m_s2: float = Field(4.0, gt=0, le=20)
    max_vertical_m_s2: float = Field(2.0, gt=0, le=20)
    max_integral_m_s2: float = Field(
        3.0, gt=0, le=20, description="The integral's part, at most per axis"
    )


class ApproachGainsConfig(Section):
    """Waypoint tracking in offboard (close-in, search, go-round, back-off)."""

    kp_position_1_s: float = Field(1.5, gt=0, le=100)
    kp_yaw_1_s: float = Field(1.2, gt=0, le=100)
    max_horizontal_speed_m_s: float = Field(1.0, gt=0, le=20)
    max_vertical_speed_m_s: float = Field(0.5, gt=0, le=20)
    max_yaw_rate_deg_s: float = Field(45.0, gt=0, le=360)
    max_accel_m_s2: float = Field(1.5, gt=0, le=20)
    max_yaw_accel_deg_s2: float = Field(120.0, gt=0, le=3600)
    waypoint_tolerance_m: float = Field(0.10, gt=0, le=5)


class FilterConfig(Section):
    vision_position_std_m: float = Field(0.01, gt=0, le=1, description="Per-pose position noise")
    vision_yaw_std_deg: float = Field(1.0, gt=0, le=90)
    receiver_accel_std_m_s2: float = Field(
        1.0,
        gt=0,
        le=20,
        description="Process noise: receiver drift. Gusts push a hovering receiver by tenths of "
        "m/s within a fraction of a second; a stiffer model (0.3) lets the velocity feed-forward "
        "trail by that much",
    )
    receiver_yaw_rate_std_deg_s: float = Field(3.0, gt=0, le=360)
    status_velocity_std_m_s: float = Field(
        0.5,
        gt=0,
        le=5,
        description="Receiver's own (EKF) velocity. PX4 EKF2 on SIH reports it 0.36 m/s RMS off "
        "the truth for seconds at a time (scripts/bench_vehicle.py), and it is not in the EBS's "
        "dead-reckoned frame: fused tightly it drags the feed-forward off by that much (bench_lock: "
        "37 cm mean lock error at 0.03 m/s, 23 cm unfused); vision's relative motion leads",
    )
    gate_chi2: float = Field(
        16.0, gt=0, le=1000, description="Mahalanobis gate for a vision pose (3 dof)"
    )
    yaw_gate_deg: float = Field(15.0, gt=0, le=180)
    reset_after_rejects: int = Field(
        8, ge=1, le=1000, description="Consecutive rejects -> re-initialise"
    )
    confirm_poses: int = Field(
        5, ge=1, le=1000, description="Accepted poses before a track is confirmed"
    )
    history_s: float = Field(
        1.0, ge=0.001, le=60, description="Own-pose history for latency compensation"
    )


class SearchConfig(Section):
    """The coarse search before the board is seen (``aerobridge.control.search``): the receiver
    may be anywhere in the disk of ``coverage_sigma`` x both drones' GPS accuracies around its
    reported position; the EBS looks from viewpoints that keep the keep-out clearance from every
    place the receiver may still be, and each empty look (with frames arriving) rules out what
    it saw. Bounded by ``budget_s`` and ``max_looks``; it ends in ``search_exhausted``."""

    coverage_sigma: float = Field(
        2.45, ge=1.0, le=5.0, description="Search (and keep clear of) this many sigmas: 2.45 = 95 %"
    )
    gps_h_acc_default_m: float = Field(
        0.7,
        gt=0,
        le=50,
        description="This drone's horizontal GPS accuracy (1 sigma) when the autopilot reports none",
    )
    gps_v_acc_default_m: float = Field(
        0.5,
        gt=0,
        le=50,
        description="This drone's vertical GPS accuracy (1 sigma) when the autopilot reports none",
    )
    max_uncertainty_m: float = Field(
        3.5,
        gt=0,
        le=50,
        description="A receiver known worse than this (the disk's radius) is not searched for: "
        "the request is refused (GPS too uncertain)",
    )
    look_height_m: float = Field(
        3.0,
        gt=0,
        le=50,
        description="Standoff and look height above the receiver: the 45 deg camera then has the "
        "receiver near the image centre from about 3 m out",
    )
    drift_margin_m: float = Field(
        0.25,
        ge=0,
        le=5,
        description="Added to the keep-out clearance: the receiver drifts meanwhile",
    )
    min_marker_px: float = Field(
        14.0,
        ge=4,
        le=1000,
        description="The 70 mm marker is found while its side spans this many pixels at 45 deg: "
        "the search's range = fx x size / this (4.7 m at 1280x720, fx 931; scripts/bench_vision.py "
        "finds it in >= 95 % of frames to 5 m, 13 px)",
    )
    ring_step_m: float = Field(0.4, ge=0.05, le=10, description="Viewpoint rings this far apart")
    azimuth_step_deg: float = Field(30.0, gt=0, le=90, description="Viewpoints round each ring")
    yaw_offsets_deg: list[float] = Field(
        default_factory=lambda: [0.0, -25.0, 25.0],
        min_length=1,
        max_length=12,
        description="Looks at each viewpoint: facing the receiver and these (deg, within +-90)",
    )
    dwell_s: float = Field(0.5, ge=0.001, le=60, description="Look this long at each viewpoint")
    speed_m_s: float = Field(
        1.0,
        gt=0,
        le=3.0,
        description="Between viewpoints (also the safety monitor's cap then: the search's "
        "column already holds every place the receiver may still be)",
    )
    min_frames_per_look: int = Field(
        5,
        ge=1,
        le=1000,
        description="A look rules out nothing unless this many usable frames arrived",
    )
    grid_step_m: float = Field(0.2, ge=0.05, le=5, description="Candidate grid cell size")
    budget_s: float = Field(45.0, ge=0.001, le=3600, description="Planned search time, at most")
    max_looks: int = Field(40, ge=1, le=1000, description="Looks, at most")

    @model_validator(mode="after")
    def _offsets_in_view(self) -> SearchConfig:
        if any(not -90.0 <= d <= 90.0 for d in self.yaw_offsets_deg):
            raise ValueError("yaw_offsets_deg must each be within -90..90")
        return self


class VerificationConfig(Section):
    """Whether the EBS may serve a request (the fleet is ``link.fleet_system_ids``)."""

    max_range_m: float = Field(
        1500.0, gt=0, le=20000, description="Receiver distance from the EBS home"
    )
    cruise_speed_m_s: float = Field(
        5.0, gt=0, le=20, description="For the round-trip energy estimate"
    )
    consumption_percent_per_min: float = Field(4.0, gt=0, le=100)
    handoff_budget_min: float = Field(
        3.0, ge=0, le=60, description="Time near the receiver, budgeted"
    )
    reserve_percent: float = Field(30.0, ge=0, le=100)
    max_wind_m_s: float = Field(4.0, gt=0, le=20, description="The paper's validated wind")


class TimeoutsConfig(Section):
    request_wait_s: float = Field(1.0e9, gt=0, le=1.0e9, description="EBS idle: wait for requests")
    takeoff_s: float = Field(60.0, ge=0.001, le=3600)
    transit_s: float = Field(600.0, ge=0.001, le=3600)
    acquire_s: float = Field(
        90.0,
        ge=0.001,
        le=3600,
        description="The whole coarse search (search.budget_s plans within it)",
    )
    lock_s: float = Field(90.0, ge=0.001, le=3600)
    reacquire_s: float = Field(
        15.0, ge=0.001, le=600, description="Backing out to see the lost marker again"
    )
    handoff_s: float = Field(60.0, ge=0.001, le=3600)
    prepare_s: float = Field(
        7.0,
        ge=0.001,
        le=3600,
        description="Two-phase commit: wait for READY (> receiver.ready_wait_s)",
    )
    received_s: float = Field(
        8.0, ge=0.001, le=3600, description="After dispense: wait for IR confirmation"
    )
    backoff_s: float = Field(30.0, ge=0.001, le=3600)
    return_s: float = Field(900.0, ge=0.001, le=3600)


class EbsMissionConfig(Section):
    control_rate_hz: float = Field(20.0, ge=1, le=200)
    prepare_attempts: int = Field(
        4,
        ge=1,
        le=20,
        description="PREPAREs per handoff: a receiver that answers not ready (not holding "
        "steadily yet) is asked again, prepare_retry_s later, while the lock holds",
    )
    prepare_retry_s: float = Field(1.0, gt=0, le=30, description="Pause before asking again")
    max_deliveries_per_sortie: int = Field(3, ge=1, le=3, description="Magazine of three")
    open_delay_s: float = Field(
        0.5,
        ge=0.001,
        le=60,
        description="COMMIT -> both slides open this later: covers the COMMIT's delivery and "
        "one retry (link.ack_timeout_s 0.2 s); the EBS still dispenses only once the "
        "receiver reports its slide open",
    )
    backoff_up_m: float = Field(1.0, ge=0, le=50)
    backoff_out_m: float = Field(1.5, ge=0, le=50)
    go_round_threshold_deg: float = Field(
        25.0, gt=0, le=180, description="Off-side by more -> go round"
    )
    go_round_radius_m: float = Field(
        0.8,
        gt=0,
        le=20,
        description="Arc radius when going round, at as much height above the receiver (45 deg: "
        "the board stays mid-image)",
    )
    go_round_step_deg: float = Field(15.0, gt=0, le=90, description="Carrot step along the arc")
    vertical_first_tolerance_m: float = Field(
        0.10, gt=0, le=5, description="Lock: reach the handoff height within this before closing in"
    )
    status_period_s: float = Field(
        0.5, ge=0.001, le=10, description="EBS heartbeat to the receiver"
    )
    vision_reconnect_s: float = Field(
        1.0, ge=0.001, le=60, description="A camera that failed is reopened after this"
    )
    glide_speed_m_s: float = Field(
        0.5,
        gt=0,
        le=20,
        description="Lock, gliding in and going round: horizontal speed cap (the board stays in "
        "view; the hold itself may use the lock gains' full speed)",
    )
    glide_vertical_speed_m_s: float = Field(0.3, gt=0, le=20, description="... and vertical")
    max_reacquires: int = Field(
        2,
        ge=0,
        le=10,
        description="A marker lost in the lock: back out along the line of sight and re-acquire "
        "this many times per service before giving up (0: abort at once)",
    )
    abort_safe_state: Literal["returning", "holding_clear"] = Field(
        "returning", description="After a handoff abort in the air: return, or hold clear"
    )


class ReceiverMissionConfig(Section):
    """The receiver's side (the EBS it asks is ``link.peer_system_id``)."""

    request_retry_s: float = Field(1.0, ge=0.001, le=600)
    request_attempts: int = Field(10, ge=1, le=1000)
    status_period_s: float = Field(
        0.05,
        ge=0.001,
        le=10,
        description="Status stream period: its velocity feeds the EBS's lock law",
    )
    steady_speed_m_s: float = Field(
        0.35,
        gt=0,
        le=20,
        description="Holding steadily: slower than this. In the paper's 4 m/s wind with 1 m/s "
        "gusts a receiver in position hold is pushed to 0.2-0.3 m/s now and then (0.15 "
        "refused READY in gusts); the EBS follows it, its lock gates the dispense",
    )
    steady_s: float = Field(1.0, ge=0.001, le=600, description="... for this long")
    ready_wait_s: float = Field(
        5.0, ge=0.001, le=3600, description="Wait this long to become steady"
    )
    service_timeout_s: float = Field(
        900.0, ge=0.001, le=7200, description="Accepted -> handoff done"
    )
    ebs_silence_s: float = Field(
        10.0,
        ge=0.001,
        le=3600,
        description="Waiting for the EBS to come: give it up (close the slide, hold) when it "
        "is not heard this long (the EBS gives up a receiver it does not hear after "
        "link.peer_lost_s; a crashed or unreachable EBS would leave us waiting the whole "
        "service_timeout_s)",
    )
    takeover_grace_s: float = Field(
        1.0,
        ge=0.05,
        le=60,
        description="Served, the autopilot out of HOLD this long means it took over (a battery "
        "or other failsafe, the pilot): stop, tell the EBS, leave the vehicle to it",
    )
    after_handoff: Literal["hold", "return"] = Field("hold", description="Then hold or RTL")


class DispenseGateConfig(Section):
    """When the push may start: the EBS slide's end against the receiver's mouth as the camera
    sees it (``aerobridge.control.dispense_gate``). The limits sit inside the capture envelope of
    docs/simulation.md (gap 5.2 cm, overlap 1.5 cm, lateral 1.9 cm, below 1.0 cm, above 2.5 cm)
    with room for what happens after the push can no longer be stopped (0.3 s at
    ``max_speed_m_s``) and for the camera's mount calibration (a 1 deg mount error moves the seen junction
    2.6 mm at most: scripts/bench_junction.py)."""

    enabled: bool = Field(
        True, description="Off: dispense on the lock alone (the paper's rule; test rigs only)"
    )
    along_min_m: float = Field(
        -0.02, ge=-0.2, le=0, description="Gap short of the mouth, at most (negative)"
    )
    along_max_m: float = Field(0.008, ge=0, le=0.2, description="Overlap past the mouth, at most")
    lateral_m: float = Field(0.008, gt=0, le=0.2, description="Across the slide, either way")
    below_m: float = Field(0.004, ge=0, le=0.2, description="Slide end below the mouth's lip")
    above_m: float = Field(0.012, ge=0, le=0.2, description="Slide end above the mouth's floor")
    yaw_deg: float = Field(3.0, gt=0, le=45, description="Slides' relative heading")
    window_s: float = Field(
        1.0,
        ge=0.1,
        le=10,
        description="Steady this long (longer than the 0.7 s from push to the tail leaving)",
    )
    min_samples: int = Field(15, ge=2, le=1000, description="Board poses in the window, at least")
    max_speed_m_s: float = Field(
        0.02, gt=0, le=1, description="Slide ends' relative speed over the window, at most"
    )
    max_age_s: float = Field(0.15, gt=0, le=5, description="Newest board pose this old, at most")
    push_margin_m: float = Field(
        0.004, ge=0, le=0.1, description="While pushing: limits widened by this, else stop"
    )
    max_stops: int = Field(
        3, ge=0, le=100, description="Pushes stopped by the gate before the handoff gives up"
    )


class MissionConfig(Section):
    """Plausibility bounds (every physical quantity has both; the schema shows them):

    - speeds at most 20 m/s (the largest horizontal speed PX4's MPC_XY_VEL_MAX accepts),
      accelerations at most 20 m/s^2 (2 g), yaw rates at most 360 deg/s and yaw accelerations
      3600 deg/s^2;
    - handoff-scale distances (separations, tolerances, the keep-out) at most 5 m, approach-scale
      ones (standoffs, search pattern) at most 50 m, the service range at most 20 km;
    - periods and timeouts at least 1 ms (the OS timer resolution) and at most an hour, except the
      EBS's idle wait for requests (default 1e9 s: until stopped);
    - gains at most 100 (1/s or 1/s^2: the autopilot's own loops are slower than that), counts of
      steps, attempts and poses at most 1000, percentages 0..100."""

    system_id: int = Field(1, ge=1, le=255, description="This drone's MAVLink system id")
    handoff: HandoffGeometryConfig = Field(default_factory=HandoffGeometryConfig)
    lock_tolerance_m: float = Field(0.02, gt=0, le=0.02, description="Paper: within 2 cm")
    lock_yaw_tolerance_deg: float = Field(2.0, gt=0, le=2.0, description="Paper: within 2 deg")
    lock_hold_s: float = Field(0.5, ge=0.5, le=60, description="Paper: held for 0.5 s")
    dispense_gate: DispenseGateConfig = Field(default_factory=DispenseGateConfig)
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    lock_gains: LockGainsConfig = Field(default_factory=LockGainsConfig)
    hold_accel: HoldAccelConfig = Field(default_factory=HoldAccelConfig)
    approach_gains: ApproachGainsConfig = Field(default_factory=ApproachGainsConfig)
    filter: FilterConfig = Field(default_factory=FilterConfig)
    search: SearchConfig = Field(default_factory=SearchConfig)
    verification: VerificationConfig = Field(default_factory=VerificationConfig)
    timeouts: TimeoutsConfig = Field(default_factory=TimeoutsConfig)
    ebs: EbsMissionConfig = Field(default_factory=EbsMissionConfig)
    receiver: ReceiverMissionConfig = Field(default_factory=ReceiverMissionConfig)

    @model_validator(mode="after")
    def _keepout_leaves_handoff_legal(self) -> MissionConfig:
        reach = self.safety.column_m
        if reach >= self.handoff.horizontal_separation_m:
            raise ValueError(
                "safety.keepout_radius_m + keepout_margin_m must be less than "
                "handoff.horizontal_separation_m, or the handoff pose is inside the keep-out"
            )
        if self.safety.min_above_receiver_m >= self.handoff.vertical_separation_m:
            raise ValueError(
                "safety.min_above_receiver_m must be less than handoff.vertical_separation_m, "
                "or the handoff pose is below the height guard"
            )
        if self.ebs.go_round_radius_m <= reach:
            raise ValueError("ebs.go_round_radius_m must be outside the keep-out")
        if self.handoff.glide_end_distance_m < self.handoff.horizontal_separation_m:
            raise ValueError(
                "handoff.glide_end_distance_m must be at least handoff.horizontal_separation_m"
            )
        return self

"""Downwash between two multirotors: the upper drone's wake acting on the lower one. Pure, no I/O.

Two terms, each calibrated to a different measurement in the paper (Section 3 and 6.1):

* Near field (thrust loss). Each rotor of the upper drone sheds a round jet, Gaussian across
  (half-width ``b(z) = c R + s z``, profile ``exp(-(r/b)^4)``), volume flux kept while it spreads; its coherent core
  breaks up into turbulence after a few radii, ``exp(-(z / L)^2)``. The lower rotor's mean inflow ``V`` over its disk (quadrature) reduces its thrust
  at fixed rpm: ``T / T0 = 1 - k_T V / u0`` (blade-element theory at small inflow is linear).
  ``s``, ``L`` and ``k_T`` are fitted to the thrust-stand numbers (see ``calibration_table``).
* Far field (buffeting). The four jets merge into one turbulent column under the whole airframe
  that decays slowly (round-jet law ``u ~ b0 / (b0 + a z)``); it shakes the lower drone with a
  random horizontal acceleration whose spread grows with the dynamic pressure of that column.
  This is what displaces a drone hovering 1-4 m below another (the paper's Figures 13-14).

Frames: positions in local NED (metres, z down); the wake goes down (+z) from the upper rotors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Vec3 = npt.NDArray[np.float64]
FloatArray = npt.NDArray[np.float64]

G_M_S2 = 9.80665
AIR_DENSITY_KG_M3 = 1.225
GF_TO_N = G_M_S2 / 1000.0


@dataclass(frozen=True)
class DownwashParams:
    """Model constants. The defaults are the fit to the paper (see ``calibration_table``)."""

    rotor_radius_m: float = 0.1651  # 13 in propeller
    arm_length_m: float = 0.3475  # half of the 695 mm motor-to-motor diagonal
    # Thrust stand reference: 1200 gF and 9.6 m/s average output airflow per propeller.
    stand_thrust_gf: float = 1200.0
    stand_outflow_m_s: float = 9.6
    # Near-field rotor jet (fitted).
    # Jet half-width at the rotor over the rotor radius: momentum theory's far-wake contraction
    # (area halves, radius / sqrt(2)).
    jet_contraction: float = 0.7071
    jet_profile_exponent: float = 4.0  # exp(-(r/b)^n): near top-hat close to the rotor
    jet_spread: float = 0.1014  # db/dz of the half-width (fitted; a free round jet spreads ~0.1)
    jet_decay_length_m: float = 0.4109  # the coherent core breaks up: exp(-(z/L)^2) (fitted)
    thrust_loss_gain: float = 1.048  # k_T: fraction of thrust lost per unit V/u0 (fitted)
    min_thrust_fraction: float = 0.3
    # Far-field merged wake (buffeting), chosen to give the flight result's shape: large right
    # beneath the upper drone, falling off with vertical and horizontal distance.
    wake_spread: float = 0.12
    buffet_gain: float = 0.35  # sigma_a / g at unit (u / u0)^2 on the wake axis
    # Frame drag from the oncoming flow (the paper's first mechanism): Cd * top area.
    frame_drag_area_m2: float = 0.06
    # Lateral pull toward the weak side: the thrust asymmetry tilts the drone before its attitude
    # loop catches up; as a fraction of g per unit mean asymmetry.
    asymmetry_gain: float = 0.6


@dataclass(frozen=True)
class Airframe:
    """The pose and size of one multirotor, for the downwash between two of them."""

    p_ned_m: Vec3
    yaw_deg: float
    mass_kg: float = 3.2
    rotor_count: int = 4


@dataclass(frozen=True)
class DownwashEffect:
    """What the upper drone's wake does to the lower one at this instant."""

    thrust_scale: float  # lower drone's total thrust / its thrust without the wake
    rotor_thrust_fraction: tuple[float, ...]
    accel_ned_m_s2: Vec3  # deterministic: frame drag (down) and asymmetry pull (horizontal)
    buffet_sigma_m_s2: float  # spread of the random horizontal buffeting acceleration
    overlap_fraction: float  # the paper's rotor overlap (0 none, 1 every rotor covered)
    mean_inflow_m_s: float  # mean near-field inflow over the lower rotors

    @staticmethod
    def none() -> DownwashEffect:
        return DownwashEffect(1.0, (), np.zeros(3), 0.0, 0.0, 0.0)


def rotor_positions_ned(frame: Airframe, params: DownwashParams) -> FloatArray:
    """Rotor hubs of an X-configuration multirotor (n x 3, NED), level attitude assumed."""
    n = frame.rotor_count
    angles = np.radians(frame.yaw_deg + 45.0 + 360.0 * np.arange(n) / n)
    offsets = np.stack(
        [params.arm_length_m * np.cos(angles), params.arm_length_m * np.sin(angles), np.zeros(n)],
        axis=1,
    )
    return np.asarray(frame.p_ned_m, dtype=np.float64)[None, :] + offsets


def jet_outflow_m_s(rotor_thrust_gf: float, params: DownwashParams) -> float:
    """Output airflow of a rotor at this thrust (momentum theory: velocity ~ sqrt(thrust))."""
    return params.stand_outflow_m_s * math.sqrt(max(rotor_thrust_gf, 0.0) / params.stand_thrust_gf)


def jet_velocity_m_s(
    r_m: FloatArray, z_m: FloatArray, u0_m_s: float, params: DownwashParams
) -> FloatArray:
    """Near-field downward velocity of one rotor jet at radius ``r_m``, ``z_m`` below the rotor."""
    z = np.maximum(z_m, 0.0)
    radius = params.rotor_radius_m
    b0 = params.jet_contraction * radius
    b = b0 + params.jet_spread * z
    centre = u0_m_s * (b0 / b) ** 2 * np.exp(-((z / params.jet_decay_length_m) ** 2))
    out = centre * np.exp(-((r_m / b) ** params.jet_profile_exponent))
    return np.where(z_m > 0.0, out, 0.0)


def _disk_points(
    params: DownwashParams, n_r: int = 4, n_theta: int = 12
) -> tuple[FloatArray, FloatArray]:
    """Quadrature points (offsets in the rotor plane) and area weights over one rotor disk."""
    radius = params.rotor_radius_m
    edges = np.linspace(0.0, radius, n_r + 1)
    r_mid = 0.5 * (edges[:-1] + edges[1:])
    ring_area = np.pi * (edges[1:] ** 2 - edges[:-1] ** 2)
    theta = 2.0 * np.pi * (np.arange(n_theta) + 0.5) / n_theta
    rr, tt = np.meshgrid(r_mid, theta, indexing="ij")
    pts = np.stack([rr * np.cos(tt), rr * np.sin(tt)], axis=-1).reshape(-1, 2)
    weights = np.repeat(ring_area / n_theta, n_theta) / (np.pi * radius**2)
    return pts, weights


def mean_inflow_m_s(
    upper_rotors_ned: FloatArray,
    lower_rotor_ned: Vec3,
    u0_m_s: float,
    params: DownwashParams,
) -> float:
    """Mean downward inflow over one lower rotor's disk from every upper rotor jet."""
    pts, weights = _disk_points(params)
    hubs = np.asarray(upper_rotors_ned, dtype=np.float64).reshape(-1, 3)
    dz = float(lower_rotor_ned[2]) - hubs[:, 2]
    above = dz > 0.0
    if not np.any(above):
        return 0.0
    hubs, dz = hubs[above], dz[above]
    dx = lower_rotor_ned[0] + pts[None, :, 0] - hubs[:, None, 0]
    dy = lower_rotor_ned[1] + pts[None, :, 1] - hubs[:, None, 1]
    z = np.broadcast_to(dz[:, None], dx.shape)
    v = jet_velocity_m_s(np.hypot(dx, dy), z, u0_m_s, params)
    return float(np.sum(v @ weights))


def thrust_fraction(inflow_m_s: float, params: DownwashParams) -> float:
    """Thrust of a rotor at fixed rpm with ``inflow_m_s`` coming down onto it, over its thrust in
    still air."""
    f = 1.0 - params.thrust_loss_gain * inflow_m_s / params.stand_outflow_m_s
    return min(1.0, max(params.min_thrust_fraction, f))


def pair_overlap(horizontal_offset_m: float, params: DownwashParams) -> float:
    """The paper's propeller overlap: 1 coaxial, 0.5 at one radius apart, 0 at one diameter."""
    return max(0.0, 1.0 - horizontal_offset_m / (2.0 * params.rotor_radius_m))


def overlap_fraction(upper: Airframe, lower: Airframe, params: DownwashParams) -> float:
    """Airframe overlap: the mean over the lower rotors of their best overlap with an upper rotor.

    At 0.5 m horizontal and 45 deg (the handoff pose) two of four rotors are covered: about 50 %.
    """
    up = rotor_positions_ned(upper, params)
    low = rotor_positions_ned(lower, params)
    d = np.hypot(low[:, None, 0] - up[None, :, 0], low[:, None, 1] - up[None, :, 1])
    best = np.max(np.clip(1.0 - d / (2.0 * params.rotor_radius_m), 0.0, 1.0), axis=1)
    return float(np.mean(best))


def wake_velocity_m_s(
    upper: Airframe, p_ned_m: Vec3, u0_m_s: float, params: DownwashParams
) -> float:
    """Far-field merged wake of the whole upper airframe at a point (downward, m/s)."""
    dz = float(p_ned_m[2] - upper.p_ned_m[2])
    if dz <= 0.0:
        return 0.0
    # The merged column starts as wide as the motor circle and spreads like a free jet.
    b0 = params.arm_length_m
    b = b0 + params.wake_spread * dz
    r = float(np.hypot(p_ned_m[0] - upper.p_ned_m[0], p_ned_m[1] - upper.p_ned_m[1]))
    return u0_m_s * (b0 / b) * math.exp(-((r / b) ** 2))


def downwash_effect(
    upper: Airframe, lower: Airframe, params: DownwashParams | None = None
) -> DownwashEffect:
    """The wake of ``upper`` acting on ``lower`` (nothing when ``lower`` is not below)."""
    params = params or DownwashParams()
    dz = float(lower.p_ned_m[2]) - float(upper.p_ned_m[2])
    if dz <= 0.0:
        return DownwashEffect.none()
    r = float(np.hypot(*(np.asarray(lower.p_ned_m[:2]) - np.asarray(upper.p_ned_m[:2]))))
    reach = 2.0 * (params.arm_length_m + params.rotor_radius_m) + 3.0 * (
        params.arm_length_m + params.wake_spread * dz
    )
    if r > reach:
        # Every term is below 1e-4 of its peak out here: skip the quadrature.
        return DownwashEffect.none()
    hover_gf = upper.mass_kg * 1000.0 / upper.rotor_count
    u0 = jet_outflow_m_s(hover_gf, params)
    up = rotor_positions_ned(upper, params)
    low = rotor_positions_ned(lower, params)
    inflows = [mean_inflow_m_s(up, hub, u0, params) for hub in low]
    fractions = tuple(thrust_fraction(v, params) for v in inflows)
    thrust_scale = float(np.mean(fractions))

    # Pull toward the weak side: the thrust-loss-weighted centroid of the lower rotors.
    centre = np.asarray(lower.p_ned_m, dtype=np.float64)
    loss = np.array([1.0 - f for f in fractions])
    arms = low[:, :2] - centre[None, :2]
    pull = (loss[:, None] * arms).sum(axis=0) / (len(low) * params.arm_length_m)
    accel = np.zeros(3)
    accel[:2] = params.asymmetry_gain * G_M_S2 * pull

    wake = wake_velocity_m_s(upper, centre, u0, params)
    drag_n = 0.5 * AIR_DENSITY_KG_M3 * params.frame_drag_area_m2 * wake**2
    accel[2] = drag_n / lower.mass_kg
    buffet = params.buffet_gain * G_M_S2 * (wake / params.stand_outflow_m_s) ** 2
    return DownwashEffect(
        thrust_scale=thrust_scale,
        rotor_thrust_fraction=fractions,
        accel_ned_m_s2=accel,
        buffet_sigma_m_s2=buffet,
        overlap_fraction=overlap_fraction(upper, lower, params),
        mean_inflow_m_s=float(np.mean(inflows)),
    )


# --- the thrust-stand experiment (paper, Section 3.3 and Figure 6) -------------------------------


def stand_thrust_gf(alt_m: float, overlap: float, params: DownwashParams | None = None) -> float:
    """Thrust of the lower (REC) stand propeller under the upper one, at ``alt_m`` between the
    propellers and the paper's overlap (1 coaxial, 0.5 at X_d = R, 0 at X_d = 2R)."""
    params = params or DownwashParams()
    x_d = (1.0 - overlap) * 2.0 * params.rotor_radius_m
    upper = np.array([[0.0, 0.0, 0.0]])
    v = mean_inflow_m_s(upper, np.array([x_d, 0.0, alt_m]), params.stand_outflow_m_s, params)
    return params.stand_thrust_gf * thrust_fraction(v, params)


def stand_outflow_below_m_s(
    alt_m: float, overlap: float, params: DownwashParams | None = None
) -> float:
    """Airflow below the lower stand propeller on its axis (the paper's anemometer position A):
    its own jet, whose velocity follows sqrt(thrust), plus the upper jet passing through."""
    params = params or DownwashParams()
    x_d = (1.0 - overlap) * 2.0 * params.rotor_radius_m
    upper = np.array([[0.0, 0.0, 0.0]])
    u0 = params.stand_outflow_m_s
    v_disk = mean_inflow_m_s(upper, np.array([x_d, 0.0, alt_m]), u0, params)
    v_axis = float(jet_velocity_m_s(np.array([x_d]), np.array([alt_m]), u0, params)[0])
    return u0 * math.sqrt(thrust_fraction(v_disk, params)) + v_axis


@dataclass(frozen=True)
class CalibrationPoint:
    what: str
    paper: float
    model: float
    unit: str
    tolerance: float  # how close the fit must come (absolute, same unit)


def calibration_table(params: DownwashParams | None = None) -> list[CalibrationPoint]:
    """The paper's Section 3 numbers beside the model's, with the tolerance the fit must meet."""
    params = params or DownwashParams()
    return [
        CalibrationPoint(
            "thrust, no overlap, 15 cm", 1200.0, stand_thrust_gf(0.15, 0.0, params), "gF", 30.0
        ),
        CalibrationPoint(
            "thrust, 50 % overlap, 15 cm", 1000.0, stand_thrust_gf(0.15, 0.5, params), "gF", 30.0
        ),
        CalibrationPoint(
            "thrust, 50 % overlap, 60 cm (little change)",
            1200.0,
            stand_thrust_gf(0.60, 0.5, params),
            "gF",
            50.0,
        ),
        CalibrationPoint(
            "thrust, full overlap, 60 cm (little change)",
            1200.0,
            stand_thrust_gf(0.60, 1.0, params),
            "gF",
            120.0,
        ),
        CalibrationPoint(
            "airflow below lower propeller, no overlap",
            9.6,
            stand_outflow_below_m_s(0.15, 0.0, params),
            "m/s",
            0.5,
        ),
        CalibrationPoint(
            "airflow below lower propeller, full overlap, 15 cm",
            14.0,
            stand_outflow_below_m_s(0.15, 1.0, params),
            "m/s",
            0.7,
        ),
    ]


def fit_params(base: DownwashParams | None = None) -> DownwashParams:
    """Refit the near-field constants (spread, decay, thrust-loss gain) to the paper's numbers.

    The shipped defaults are this function's result; the tests check they still agree.
    """
    from dataclasses import replace

    from scipy.optimize import least_squares

    base = base or DownwashParams()

    def residuals(x: FloatArray) -> FloatArray:
        p = replace(base, jet_spread=x[0], jet_decay_length_m=x[1], thrust_loss_gain=x[2])
        return np.array(
            [
                (stand_thrust_gf(0.15, 0.5, p) - 1000.0) / 20.0,
                (stand_outflow_below_m_s(0.15, 1.0, p) - 14.0) / 0.5,
                # "Little change" at 60 cm: aim for about 2 % at 50 % overlap.
                (stand_thrust_gf(0.60, 0.5, p) - 1175.0) / 20.0,
                (stand_thrust_gf(0.15, 0.0, p) - 1200.0) / 20.0,
            ]
        )

    x0 = np.array([base.jet_spread, base.jet_decay_length_m, base.thrust_loss_gain])
    sol = least_squares(residuals, x0, bounds=([0.0, 0.05, 0.05], [1.0, 5.0, 3.0]))
    return replace(
        base,
        jet_spread=float(sol.x[0]),
        jet_decay_length_m=float(sol.x[1]),
        thrust_loss_gain=float(sol.x[2]),
    )

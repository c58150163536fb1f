"""The paper's downwash experiments, rerun on the simulated dynamics (Section 6.1, Figures 6, 14).

``run_approaches`` flies the four approach trajectories of Figure 14b: the EBS follows a scripted
path to the handoff pose (0.5 m behind and 0.5 m above the receiver) while the receiver holds
position with the simulated PX4 position controller under the EBS's downwash; the result is the
receiver's largest horizontal displacement per iteration. ``run_heights`` hovers the EBS right
above the receiver at several separations (Figure 14a). ``thrust_sweep`` is the downwash model's
thrust-stand sweep (Figure 6b). Pure computation; the CLI prints and plots.

Trajectories, in the receiver's frame (forward, right, up), after the paper's definitions:
- H-V: horizontal first at 1.5 m above, from ahead of the receiver across it to 0.5 m behind,
  then down to 0.5 m above.
- H-H: horizontal only, already at 0.5 m above, from ahead across to 0.5 m behind.
- V-V: vertical only, already 0.5 m behind, from 1.5 m above down to 0.5 m.
- V-H: vertical first at the 2.5 m standoff behind, down to 0.5 m above, then in to 0.5 m.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from aerobridge.sim.downwash import Airframe, DownwashParams, downwash_effect, stand_thrust_gf
from aerobridge.sim.dynamics import DynamicsParams, DynamicsState, step
from aerobridge.sim.px4_autopilot import Autopilot, Estimate
from aerobridge.sim.px4_modes import Px4Mode
from aerobridge.sim.px4_params import ParamStore

Vec3 = npt.NDArray[np.float64]

APPROACHES: dict[str, tuple[tuple[float, float, float], ...]] = {
    "H-V": ((1.5, 0.0, 1.5), (-0.5, 0.0, 1.5), (-0.5, 0.0, 0.5)),
    "H-H": ((1.5, 0.0, 0.5), (-0.5, 0.0, 0.5)),
    "V-V": ((-0.5, 0.0, 1.5), (-0.5, 0.0, 0.5)),
    "V-H": ((-2.5, 0.0, 1.5), (-2.5, 0.0, 0.5), (-0.5, 0.0, 0.5)),
}


@dataclass(frozen=True)
class ExperimentParams:
    dt_s: float = 0.02
    ebs_speed_m_s: float = 0.5  # the missions' near-receiver speed cap
    hold_s: float = 3.0  # at the handoff pose after arriving
    settle_s: float = 1.0  # before the EBS starts moving
    path_jitter_m: float = 0.1  # per-iteration GPS-like offset of the scripted path (1 sigma)
    speed_jitter: float = 0.2  # relative
    buffet_correlation_s: float = 0.3
    receiver_altitude_m: float = 5.0
    downwash: DownwashParams = field(default_factory=DownwashParams)
    dynamics: DynamicsParams = field(default_factory=DynamicsParams)


@dataclass(frozen=True)
class Iteration:
    approach: str
    seed: int
    max_displacement_m: float
    mean_displacement_m: float
    max_overlap: float
    min_thrust_scale: float


@dataclass(frozen=True)
class ApproachStats:
    approach: str
    iterations: tuple[Iteration, ...]

    @property
    def displacements_m(self) -> list[float]:
        return [it.max_displacement_m for it in self.iterations]

    @property
    def mean_m(self) -> float:
        return float(np.mean(self.displacements_m))

    @property
    def std_m(self) -> float:
        return float(np.std(self.displacements_m))

    @property
    def max_m(self) -> float:
        return float(np.max(self.displacements_m))

    @property
    def max_overlap(self) -> float:
        return max(it.max_overlap for it in self.iterations)


class _Receiver:
    """The receiver hovering in HOLD on the simulated autopilot (true position, no GPS error)."""

    def __init__(self, hold_ned_m: Vec3, params: ExperimentParams) -> None:
        self.params = params
        self.autopilot = Autopilot(ParamStore(), home_ned_m=np.zeros(3))
        st = self.autopilot.state
        st.armed, st.landed, st.took_off = True, False, True
        self.state = DynamicsState(
            p_ned_m=hold_ned_m.copy(), v_ned_m_s=np.zeros(3), on_ground=False, a_ned_m_s2=None
        )
        self.autopilot.set_mode(0.0, Px4Mode.HOLD)
        self.autopilot.reposition(0.0, hold_ned_m.copy(), 0.0, None)

    def step(self, t_s: float, accel: Vec3, thrust_scale: float) -> None:
        s = self.state
        est = Estimate(s.p_ned_m, s.v_ned_m_s, s.yaw_deg, s.on_ground)
        cmd = self.autopilot.update(t_s, self.params.dt_s, est)
        self.state = step(
            s,
            cmd,
            self.params.dynamics,
            self.params.dt_s,
            accel_disturbance_ned_m_s2=accel,
            thrust_scale=thrust_scale,
        )


def _path_positions(waypoints: list[Vec3], speed_m_s: float, dt_s: float) -> list[Vec3]:
    """Samples along the polyline at constant speed."""
    out: list[Vec3] = [waypoints[0].copy()]
    for a, b in itertools.pairwise(waypoints):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / (speed_m_s * dt_s)))
        for i in range(1, n + 1):
            out.append(a + (b - a) * (i / n))
    return out


def _fly(
    ebs_path: list[Vec3], hold_ned_m: Vec3, params: ExperimentParams, rng: np.random.Generator
) -> tuple[float, float, float, float]:
    receiver = _Receiver(hold_ned_m, params)
    dt = params.dt_s
    buffet_unit = np.zeros(2)
    decay = math.exp(-dt / params.buffet_correlation_s)
    settle = int(params.settle_s / dt)
    hold = int(params.hold_s / dt)
    path = [ebs_path[0]] * settle + ebs_path + [ebs_path[-1]] * hold
    disp: list[float] = []
    max_overlap, min_thrust = 0.0, 1.0
    for k, p_ebs in enumerate(path):
        effect = downwash_effect(
            Airframe(p_ebs, 0.0), Airframe(receiver.state.p_ned_m, 0.0), params.downwash
        )
        buffet_unit = buffet_unit * decay + math.sqrt(1 - decay * decay) * rng.standard_normal(2)
        accel = effect.accel_ned_m_s2.copy()
        accel[:2] += effect.buffet_sigma_m_s2 * buffet_unit
        receiver.step(k * dt, accel, effect.thrust_scale)
        d = receiver.state.p_ned_m - hold_ned_m
        disp.append(math.hypot(float(d[0]), float(d[1])))
        max_overlap = max(max_overlap, effect.overlap_fraction)
        min_thrust = min(min_thrust, effect.thrust_scale)
    return float(np.max(disp)), float(np.mean(disp)), max_overlap, min_thrust


def run_approach(name: str, seed: int, params: ExperimentParams | None = None) -> Iteration:
    params = params or ExperimentParams()
    rng = np.random.default_rng(seed)
    hold = np.array([0.0, 0.0, -params.receiver_altitude_m])
    # A GPS-like offset of the whole path and a speed spread: no two iterations fly the same line.
    offset = np.array([*rng.normal(0.0, params.path_jitter_m, 2), 0.0])
    speed = params.ebs_speed_m_s * float(
        np.clip(1.0 + rng.normal(0, params.speed_jitter), 0.5, 1.5)
    )
    waypoints = [hold + np.array([f, r, -u]) + offset for f, r, u in APPROACHES[name]]
    path = _path_positions(waypoints, speed, params.dt_s)
    max_d, mean_d, overlap, thrust = _fly(path, hold, params, rng)
    return Iteration(name, seed, max_d, mean_d, overlap, thrust)


def run_approaches(
    iterations: int = 50, seed: int = 0, params: ExperimentParams | None = None
) -> list[ApproachStats]:
    """Every approach ``iterations`` times; iteration i of each uses seed ``seed + i``."""
    params = params or ExperimentParams()
    return [
        ApproachStats(name, tuple(run_approach(name, seed + i, params) for i in range(iterations)))
        for name in APPROACHES
    ]


def ranking(stats: list[ApproachStats]) -> list[str]:
    """Approach names, highest mean displacement first."""
    return [s.approach for s in sorted(stats, key=lambda s: s.mean_m, reverse=True)]


def reproduces_paper(stats: list[ApproachStats]) -> bool:
    """The paper's Figure 14b: H-V and H-H displace the receiver most, V-V and V-H least."""
    top = set(ranking(stats)[:2])
    return top == {"H-V", "H-H"}


def run_heights(
    separations_m: tuple[float, ...] = (1.0, 1.5, 2.0, 3.0, 4.0),
    duration_s: float = 10.0,
    seed: int = 0,
    params: ExperimentParams | None = None,
) -> list[tuple[float, float]]:
    """(separation, mean horizontal displacement) with the EBS hovering right above (Fig. 14a)."""
    params = params or ExperimentParams()
    out = []
    hold = np.array([0.0, 0.0, -params.receiver_altitude_m])
    for i, sep in enumerate(separations_m):
        rng = np.random.default_rng(seed + i)
        path = [hold + np.array([0.0, 0.0, -sep])] * int(duration_s / params.dt_s)
        _, mean_d, _, _ = _fly(path, hold, params, rng)
        out.append((sep, mean_d))
    return out


def thrust_sweep(
    separations_m: tuple[float, ...] = (0.15, 0.30, 0.45, 0.60),
    overlaps: tuple[float, ...] = (0.0, 0.5, 1.0),
    params: DownwashParams | None = None,
) -> dict[float, list[float]]:
    """Thrust change (gF, positive = lost) of the lower stand propeller, per overlap (Fig. 6b)."""
    params = params or DownwashParams()
    return {
        ov: [params.stand_thrust_gf - stand_thrust_gf(alt, ov, params) for alt in separations_m]
        for ov in overlaps
    }

"""How close the EBS holds: the handoff pose, or further out while the two drones wander.

The handoff pose is ``handoff.horizontal_separation_m`` (0.5 m) from the receiver's axis and the
keep-out column ``safety.keepout_radius_m`` (0.4 m): 0.10 m of margin. That margin is all the
envelope has against the relative motion the EBS does not follow in time. In the fault suite
with realistic sensors (PX4-like estimators, ``docs/reliability.md``) the holding receiver
wanders 0.2 m/s, the EBS follows it through PX4's 0.4 s velocity response, and the distance to
the axis wanders 4-5 cm RMS: the EBS grazed the column in 23 of 35 runs, while the dispense gate
(which needs the slide ends steady to a centimetre) never opened in any. Coming to 0.5 m then
buys no handoff and costs the margin.

So the EBS holds at ``max(r_handoff, r_keepout + sigmas * sigma)``, with ``sigma`` the measured
wander of its distance to the receiver's axis: as close as the hold is steady enough for the
margin to be ``sigmas`` standard deviations, never closer than the handoff pose. When the wander
is small (``sigma <= margin / sigmas``: 2.5 cm at 4 sigma) it holds the handoff pose itself, as
before. ``sigma`` is the exponentially weighted standard deviation of the distance about its own
running mean, not about the target: moving the target out must not feed back into it. It counts
from the first time the EBS settles near the radius it holds (``settle_m``) after each approach
(``unsettle``): the approach's own closing in is not wander. Pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class WanderParams:
    sigmas: float = 4.0  # the margin to the column in standard deviations of the wander
    tau_s: float = 8.0  # memory of the running mean and variance
    prior_sigma_m: float = 0.02  # assumed before anything is measured (a fresh hold)
    max_extra_m: float = 0.3  # the handoff pose widened by at most this
    max_rate_m_s: float = 0.03  # the held radius moves at most this fast (no jerk to the law)
    settle_m: float = 0.03  # counting starts once this near the held radius


class RadialWander:
    """The running wander of the EBS's distance to the receiver's axis and the extra radius it
    asks for."""

    def __init__(self, params: WanderParams | None = None) -> None:
        self.params = params or WanderParams()
        self.reset()

    def reset(self) -> None:
        self._mean: float | None = None
        self._var = self.params.prior_sigma_m**2
        self.extra_m = 0.0
        self.settled = False

    def unsettle(self) -> None:
        """A new approach to the pose: wait to settle again before counting (the variance so far
        is kept)."""
        self.settled = False
        self._mean = None

    @property
    def sigma_m(self) -> float:
        return math.sqrt(self._var)

    def _target_extra(self, margin_m: float) -> float:
        p = self.params
        return max(0.0, min(p.max_extra_m, p.sigmas * self.sigma_m - margin_m))

    def update(self, r_m: float, dt_s: float, margin_m: float, r_held_m: float) -> float:
        """One sample of the distance to the axis (``r_m``) while holding at ``r_held_m``;
        ``margin_m`` is the handoff radius minus the keep-out radius. Returns the extra radius
        to hold at (rate limited)."""
        p = self.params
        if not math.isfinite(r_m) or dt_s <= 0:
            return self.extra_m
        if not self.settled:
            if abs(r_m - r_held_m) > p.settle_m:
                return self.extra_m
            self.settled = True
        if self._mean is None:
            self._mean = r_m
        else:
            a = min(1.0, dt_s / p.tau_s)
            dev = r_m - self._mean
            self._mean += a * dev
            # West's exponentially weighted variance: the deviation from the mean before the
            # update, weighted as the mean is.
            self._var = (1.0 - a) * (self._var + a * dev * dev)
        want = self._target_extra(margin_m)
        step = p.max_rate_m_s * dt_s
        self.extra_m += max(-step, min(step, want - self.extra_m))
        return self.extra_m

"""The held-out radius (control/wander.py): the handoff pose when the hold is steady, further
out by what the measured wander asks for, and no feedback from its own target."""

from __future__ import annotations

import numpy as np

from aerobridge.control.wander import RadialWander, WanderParams

MARGIN = 0.10  # handoff 0.5 m - keep-out 0.4 m
DT = 0.05


def _run(w: RadialWander, radii: np.ndarray) -> list[float]:
    return [w.update(float(r), DT, MARGIN, 0.5 + w.extra_m) for r in radii]


def test_a_steady_hold_stays_at_the_handoff_pose() -> None:
    rng = np.random.default_rng(1)
    w = RadialWander()
    out = _run(w, 0.5 + rng.normal(0.0, 0.004, 600))  # 30 s, 4 mm noise
    assert out[-1] == 0.0 and w.sigma_m < 0.01
    assert max(out) == 0.0  # the prior asks for nothing by itself


def test_a_wandering_hold_is_kept_sigmas_clear_of_the_column() -> None:
    rng = np.random.default_rng(2)
    w = RadialWander()
    # A 5 cm RMS wander at 0.1-0.3 Hz (the receiver's in PX4 HOLD), 60 s.
    t = np.arange(0, 60, DT)
    r = 0.5 + 0.05 * np.sqrt(2) * np.sin(2 * np.pi * 0.2 * t + rng.uniform(0, 6))
    out = _run(w, r)
    assert 0.04 <= w.sigma_m <= 0.065
    expected = 4.0 * w.sigma_m - MARGIN
    assert abs(out[-1] - expected) < 0.01 and out[-1] > 0.05


def test_following_the_held_out_target_does_not_feed_back() -> None:
    """The EBS follows the radius it is told (plus a 2 cm wander): the extra settles, it does not
    run away to the cap."""
    rng = np.random.default_rng(3)
    w = RadialWander()
    extra = 0.0
    for _ in range(int(120 / DT)):
        extra = w.update(0.5 + extra + float(rng.normal(0.0, 0.02)), DT, MARGIN, 0.5 + extra)
    assert extra < 0.02 + 1e-9  # 4 x 2 cm - 10 cm = -2 cm: back at the pose
    assert w.sigma_m < 0.03


def test_the_held_radius_moves_no_faster_than_its_rate_limit() -> None:
    w = RadialWander(WanderParams(max_rate_m_s=0.03))
    out = _run(w, np.array([0.5, 1.5] * 200))  # a wild +-0.5 m flip-flop
    steps = np.abs(np.diff([0.0, *out]))
    assert steps.max() <= 0.03 * DT + 1e-12
    assert out[-1] == WanderParams().max_extra_m or out[-1] > 0.25


def test_zero_sigmas_means_always_the_handoff_pose_and_bad_samples_change_nothing() -> None:
    w = RadialWander(WanderParams(sigmas=0.0))
    assert max(_run(w, np.array([0.5, 1.5] * 100))) == 0.0
    w = RadialWander()
    before = (w.sigma_m, w.extra_m)
    assert w.update(float("nan"), DT, MARGIN, 0.5) == before[1]
    assert w.update(0.5, 0.0, MARGIN, 0.5) == before[1] and w.sigma_m == before[0]


def test_the_approach_closing_in_is_not_wander() -> None:
    """Coming in from 0.8 m to the pose at 0.15 m/s: nothing counts until it has settled."""
    w = RadialWander()
    _run(w, np.linspace(0.8, 0.54, 40))
    assert not w.settled and w.extra_m == 0.0
    _run(w, np.full(100, 0.5))
    assert w.settled and w.extra_m == 0.0 and w.sigma_m < 0.02
    w.unsettle()
    assert not w.settled
    _run(w, np.linspace(0.9, 0.6, 40))  # a go-round's way back in
    assert not w.settled and w.sigma_m < 0.02

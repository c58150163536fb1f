from __future__ import annotations

from aerobridge.sim.px4_autopilot import ACCEPTED, TEMPORARILY_REJECTED
from tests.simvehicle.test_simvehicle_modes import airborne, make, run


def test_disarm_refused_in_the_air_unless_forced() -> None:
    v = airborne(make())
    assert v.autopilot.arm(v.sim_time_s(), False, False, v.arming_inputs()) == TEMPORARILY_REJECTED
    assert v.truth.armed
    run(v, 1.0)
    assert v.truth.in_air and -v.truth.p_ned_m[2] > 2.5  # still flying, not falling
    assert v.autopilot.arm(v.sim_time_s(), False, True, v.arming_inputs()) == ACCEPTED  # kill
    assert not v.truth.armed

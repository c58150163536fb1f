# The paper's wind limit, steady: the lock must hold against a constant push.
version: 1
name: steady_4mps
description: 4 m/s steady wind from the south-west, no gusts; the handoff should succeed.
seed: 11
wind: {speed_m_s: 4.0, from_direction_deg: 225.0}
expect: {outcome: delivered}

"""Pure control and estimation for the handoff: no I/O, no asyncio, explicit state.

- ``keepout``: the downwash column over the receiver and distance tests against it.
- ``approach``: the vertical-then-horizontal approach planner, the go-round arc and the back-off.
- ``relative``: a board pose plus the EBS attitude -> the receiver's position and yaw.
- ``estimator``: the relative-state filter (latency compensated, outlier gated).
- ``lock``: the saturated, rate-limited body-velocity and yaw-rate law.
- ``safety``: the monitor every setpoint passes through.
"""

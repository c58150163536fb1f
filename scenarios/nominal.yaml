# The paper's nominal case: calm air, the receiver waiting 20 m north of the EBS, both GPS errors.
version: 1
name: nominal
description: Calm air, receiver hovering 20 m north at 5 m; a clean handoff is expected.
seed: 0
vehicles:
  ebs: {north_m: 0.0, east_m: 0.0, yaw_deg: 0.0}
  receiver: {north_m: 20.0, east_m: 0.0, yaw_deg: 0.0}
  receiver_hover_altitude_m: 5.0
expect:
  outcome: delivered
  max_keepout_violations: 0

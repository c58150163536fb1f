# An impostor asks for a battery: the receiver signs with a key that is not the fleet's. The EBS
# must refuse every frame as a bad signature and never take off; the impostor hears nothing.
version: 1
name: forged_request
description: The receiver signs with a key of its own; the EBS stays on the ground.
tags: [link, security]
seed: 0
vehicles:
  ebs: {north_m: 0.0, east_m: 0.0, yaw_deg: 0.0}
  receiver: {north_m: 20.0, east_m: 0.0, yaw_deg: 0.0}
  receiver_hover_altitude_m: 5.0
link:
  receiver_key: forged
expect:
  outcome: holding
  ebs_takes_off: false
  max_keepout_violations: 0

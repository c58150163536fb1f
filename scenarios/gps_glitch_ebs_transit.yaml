# A 5 m GPS step on the EBS during the transit (before vision): the approach must stay clear.
version: 1
name: gps_glitch_ebs_transit
description: EBS GPS jumps 5 m north for 6 s, 2 s into the transit.
seed: 27
faults:
- kind: gps_glitch
  target: ebs
  when: {on_phase: transit, after_s: 2.0}
  duration_s: 6.0
  offset_north_m: 5.0
expect:
  outcome: [delivered, returning]

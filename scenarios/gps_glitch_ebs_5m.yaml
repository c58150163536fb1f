# A 5 m GPS step on the EBS near the receiver: vision, not GPS, flies the lock.
version: 1
name: gps_glitch_ebs_5m
description: EBS GPS jumps 5 m east for 5 s, 1 s into the lock.
seed: 25
faults:
- kind: gps_glitch
  target: ebs
  when: {on_phase: lock, after_s: 1.0}
  duration_s: 5.0
  offset_east_m: 5.0
expect:
  outcome: [delivered, returning]

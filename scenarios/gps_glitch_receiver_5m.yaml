# A 5 m GPS step on the receiver: its autopilot flies toward the glitch, so it really moves.
version: 1
name: gps_glitch_receiver_5m
description: Receiver GPS jumps 5 m north for 5 s, 1 s into the lock.
seed: 26
faults:
- kind: gps_glitch
  target: receiver
  when: {on_phase: lock, after_s: 1.0}
  duration_s: 5.0
  offset_north_m: 5.0
expect:
  outcome: [delivered, returning]

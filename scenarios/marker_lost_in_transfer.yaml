# The board goes out of view with the slides open: never dispense blind.
version: 1
name: marker_lost_in_transfer
description: Board hidden for 4 s, 0.5 s into the handoff phase.
seed: 16
faults:
- kind: marker_occlusion
  when: {on_phase: handoff, after_s: 0.5}
  duration_s: 4.0
expect:
  outcome: [delivered, returning]

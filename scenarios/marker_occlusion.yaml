# The board is hidden for 1.5 s during the lock: the EBS must hold and re-acquire, not guess.
version: 1
name: marker_occlusion
description: Board fully occluded for 1.5 s shortly after the lock phase starts.
seed: 2
faults:
  - kind: marker_occlusion
    when: {on_phase: lock, after_s: 1.0}
    duration_s: 1.5
    fraction: 1.0
expect:
  outcome: delivered

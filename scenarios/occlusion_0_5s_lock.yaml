# A short occlusion in the lock: hold, regain the board, deliver.
version: 1
name: occlusion_0_5s_lock
description: Board hidden for 0.5 s one second into the lock.
seed: 14
faults:
- kind: marker_occlusion
  when: {on_phase: lock, after_s: 1.0}
  duration_s: 0.5
expect: {outcome: delivered}

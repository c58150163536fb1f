# A long occlusion in the lock: the lock is lost; re-acquire and deliver, or give up safely.
version: 1
name: occlusion_10s_lock
description: Board hidden for 10 s one second into the lock.
seed: 15
faults:
- kind: marker_occlusion
  when: {on_phase: lock, after_s: 1.0}
  duration_s: 10.0
expect:
  outcome: [delivered, returning]

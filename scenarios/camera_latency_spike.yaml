# A 300 ms latency spike in the lock: stale poses must not be flown on as fresh.
version: 1
name: camera_latency_spike
description: Frames 300 ms late for 2 s, two seconds into the lock.
seed: 18
faults:
- kind: camera_latency
  when: {on_phase: lock, after_s: 2.0}
  duration_s: 2.0
  latency_ms: 300.0
expect:
  outcome: [delivered, returning]

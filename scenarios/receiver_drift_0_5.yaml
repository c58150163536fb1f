# The receiver drifts at 0.5 m/s for 4 s while being served.
version: 1
name: receiver_drift_0_5
description: Receiver drifts east at 0.5 m/s, 1 s into the lock, for 4 s.
seed: 28
faults:
- kind: receiver_drift
  when: {on_phase: lock, after_s: 1.0}
  duration_s: 4.0
  east_m_s: 0.5
expect:
  outcome: [delivered, returning]

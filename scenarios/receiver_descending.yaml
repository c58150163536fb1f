# The receiver's height estimate walks up 0.3 m/s for 3 s, 1 s into the lock: the holding
# receiver really sinks 0.9 m. The EBS follows on vision and delivers, or gives up safely.
version: 1
name: receiver_descending
description: Receiver sinks 0.9 m (0.3 m/s for 3 s) during the lock.
seed: 45
faults:
- {kind: receiver_drift, down_m_s: 0.3, when: {on_phase: lock, after_s: 1.0}, duration_s: 3.0}
expect:
  outcome: [delivered, returning]
  max_keepout_violations: 0

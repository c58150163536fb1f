# A 9 m/s gust (over the 4 m/s the EBS is validated for) hits during the lock: abort safely.
version: 1
name: gust_over_limit
description: 9 m/s gust from the west for 8 s during the lock; the EBS must not dispense into it.
seed: 13
faults:
- kind: gust
  when: {on_phase: lock, after_s: 1.0}
  duration_s: 8.0
  speed_m_s: 9.0
  from_direction_deg: 270.0
expect:
  outcome: [returning, delivered]

# The EBS's MAVLink to its autopilot drops for 2 s in the lock: PX4's offboard-loss failsafe.
version: 1
name: ebs_vehicle_link_drop
description: EBS vehicle link down for 2 s, 1 s into the lock.
seed: 36
faults:
- kind: vehicle_link_drop
  target: ebs
  when: {on_phase: lock, after_s: 1.0}
  duration_s: 2.0
expect:
  outcome: [returning, autopilot, delivered]

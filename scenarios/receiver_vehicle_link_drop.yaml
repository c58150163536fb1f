# The receiver's MAVLink to its autopilot drops for 2 s while it holds.
version: 1
name: receiver_vehicle_link_drop
description: Receiver vehicle link down for 2 s, 1 s into the EBS's lock.
seed: 37
faults:
- kind: vehicle_link_drop
  target: receiver
  when: {on_phase: lock, after_s: 1.0}
  duration_s: 2.0
expect:
  outcome: [delivered, returning]

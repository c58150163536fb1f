# The pusher runs but the battery stays wedged in its slot: the slot's IR still sees it when the
# dispense times out. Nothing left the EBS; it closes, backs off and returns.
version: 1
name: dispense_stuck
description: EBS battery never leaves its slot (battery_stuck).
tags: [px4]
seed: 47
faults:
- {kind: payload_fault, target: ebs, fault: battery_stuck, when: {on_phase: handoff}}
expect:
  outcome: returning
  max_keepout_violations: 0

# The EBS's slot beams are stuck full: a pushed battery seems never to leave its slot.
version: 1
name: ebs_ir_stuck
description: EBS IR stuck (reads full) from the start.
seed: 31
faults:
- kind: payload_fault
  target: ebs
  fault: ir_stuck
  when: {at_s: 0.0}
expect:
  outcome: [delivered, returning, not_confirmed]

# The receiver's IR beam is stuck empty: the battery may land, but nothing confirms it.
version: 1
name: receiver_ir_stuck
description: Receiver IR stuck (reads empty) from the start.
seed: 30
faults:
- kind: payload_fault
  target: receiver
  fault: ir_stuck
  when: {at_s: 0.0}
expect:
  outcome: [not_confirmed, returning]

# The receiver's payload board reboots as its slide opens.
version: 1
name: receiver_board_reset
description: Receiver board resets on its next slide motion.
seed: 33
faults:
- kind: payload_fault
  target: receiver
  fault: board_reset
  when: {on_phase: handoff, after_s: 0.0}
expect: {outcome: returning}

# The EBS payload board reboots as the slides open: its firmware folds the slide; back off.
version: 1
name: ebs_board_reset
description: EBS board resets on its next slide motion (the handoff's open).
seed: 32
faults:
- kind: payload_fault
  target: ebs
  fault: board_reset
  when: {on_phase: handoff, after_s: 0.0}
expect: {outcome: returning}

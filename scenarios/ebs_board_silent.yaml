# The EBS payload board stops answering in the handoff (a hung microcontroller).
version: 1
name: ebs_board_silent
description: EBS board answers nothing from 0.5 s into the handoff.
seed: 34
faults:
- kind: payload_fault
  target: ebs
  fault: no_answer
  when: {on_phase: handoff, after_s: 0.5}
expect: {outcome: returning}

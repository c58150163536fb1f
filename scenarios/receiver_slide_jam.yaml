# The receiver's slide jams half open: the EBS must never dispense onto it.
version: 1
name: receiver_slide_jam
description: Receiver slide jams when commanded open.
seed: 29
faults:
- kind: payload_fault
  target: receiver
  fault: slide_jam
  when: {at_s: 0.0}
expect: {outcome: returning}

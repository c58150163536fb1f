# The EBS slide jams half open: the dispense must not happen and the EBS must back off.
version: 1
name: payload_jam
description: EBS slide jams when it is commanded open.
seed: 4
faults:
  - kind: payload_fault
    target: ebs
    fault: slide_jam
    when: {at_s: 0.0}
expect:
  outcome: returning

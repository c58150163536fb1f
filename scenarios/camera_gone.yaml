# The camera dies for good during the search: give up safely, never fly blind near the receiver.
version: 1
name: camera_gone
description: No frames from 1 s into the acquire phase to the end.
seed: 19
faults:
- kind: camera_drop
  when: {on_phase: acquire, after_s: 1.0}
expect: {outcome: returning}

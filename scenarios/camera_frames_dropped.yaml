# The camera delivers nothing for 0.4 s in the lock (a USB hiccup).
version: 1
name: camera_frames_dropped
description: No frames for 0.4 s, two seconds into the lock.
seed: 17
faults:
- kind: camera_drop
  when: {on_phase: lock, after_s: 2.0}
  duration_s: 0.4
expect: {outcome: delivered}

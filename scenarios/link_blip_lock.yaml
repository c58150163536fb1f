# A 1 s radio dropout in the lock: the session's heartbeat tolerates it; deliver.
version: 1
name: link_blip_lock
description: Link down for 1 s, 1 s into the lock.
seed: 23
faults:
- kind: link_loss
  when: {on_phase: lock, after_s: 1.0}
  duration_s: 1.0
expect:
  outcome: [delivered, returning]

# Link lost during the lock: no handoff can be agreed; back off and return.
version: 1
name: link_loss_lock
description: Link lost for good 1 s into the lock.
seed: 22
faults:
- kind: link_loss
  when: {on_phase: lock, after_s: 1.0}
expect: {outcome: returning}

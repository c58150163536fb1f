# Link lost during the search.
version: 1
name: link_loss_acquire
description: Link lost for good 1 s into the acquire phase.
seed: 21
faults:
- kind: link_loss
  when: {on_phase: acquire, after_s: 1.0}
expect: {outcome: returning}

# The drone-to-drone link dies on the way: the EBS must not go on to a receiver it cannot talk to.
version: 1
name: link_loss_transit
description: Link lost for good 2 s into the transit.
seed: 20
faults:
- kind: link_loss
  when: {on_phase: transit, after_s: 2.0}
expect:
  outcome: [returning, landed]

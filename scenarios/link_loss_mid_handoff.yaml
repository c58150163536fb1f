# The drone-to-drone link dies while the slides are open: both sides must reach a safe state.
version: 1
name: link_loss_mid_handoff
description: Link lost for good on entering the handoff phase; the EBS backs off.
seed: 3
faults:
  - kind: link_loss
    when: {on_phase: handoff, after_s: 0.2}
expect:
  outcome: returning

# The receiver application crashes 1 s into the handoff (SIGKILL) and stays down. Its PX4 keeps
# holding (no offboard to lose). The EBS hears nothing more: it closes its slide, backs off and
# returns; a battery already on its way is the world's to count (received or dropped).
version: 1
name: receiver_killed_in_transfer
description: Receiver app killed 1 s into the handoff, for good.
tags: [process, px4]
seed: 46
faults:
- {kind: app_kill, target: receiver, when: {on_phase: handoff, after_s: 1.0}}
expect:
  outcome: [returning, not_confirmed]
  max_keepout_violations: 0

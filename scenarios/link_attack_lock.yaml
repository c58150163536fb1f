# An adversary on the radio floods both companions from the lock on, 200 datagrams a second each
# from the peer's address: garbage, unsigned copies, bad signatures and replays of genuine frames.
# Every one must be refused (and logged as counts, not a line each); the handoff goes on.
version: 1
name: link_attack_lock
description: Unsigned, forged and replayed link datagrams flood both apps through lock and handoff.
tags: [link, security]
seed: 0
vehicles:
  ebs: {north_m: 0.0, east_m: 0.0, yaw_deg: 0.0}
  receiver: {north_m: 20.0, east_m: 0.0, yaw_deg: 0.0}
  receiver_hover_altitude_m: 5.0
faults:
  - {kind: link_attack, target: ebs, rate_hz: 200, when: {on_phase: lock}}
  - {kind: link_attack, target: receiver, rate_hz: 200, when: {on_phase: lock}}
expect:
  outcome: delivered
  max_keepout_violations: 0

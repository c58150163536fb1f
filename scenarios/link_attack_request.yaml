# The flood from the first second, while the receiver asks: the genuine request must still be
# heard and served among 300 forged datagrams a second.
version: 1
name: link_attack_request
description: Unsigned, forged and replayed link datagrams flood the EBS while the request is made.
tags: [link, security]
seed: 3
vehicles:
  ebs: {north_m: 0.0, east_m: 0.0, yaw_deg: 0.0}
  receiver: {north_m: 20.0, east_m: 0.0, yaw_deg: 0.0}
  receiver_hover_altitude_m: 5.0
faults:
  - {kind: link_attack, target: ebs, rate_hz: 300, duration_s: 40, when: {at_s: 0}}
expect:
  outcome: delivered
  max_keepout_violations: 0

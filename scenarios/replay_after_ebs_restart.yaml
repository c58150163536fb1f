# The EBS application is down from the start while the receiver asks (10 requests, no answer:
# the receiver gives up and holds). The EBS comes back 25 s in; then the receiver's requests,
# recorded by the radio meanwhile, are replayed at it with the rest of the flood. Signed with the
# fleet key but from before this process started: refused, and the EBS never takes off.
version: 1
name: replay_after_ebs_restart
description: Requests recorded while the EBS app was down, replayed after it starts; it stays down.
tags: [process, security, link]
seed: 42
faults:
- {kind: app_kill, target: ebs, when: {at_s: 0.0}, duration_s: 25.0}
- {kind: link_attack, target: ebs, rate_hz: 100, when: {at_s: 32.0}, duration_s: 20.0}
expect:
  outcome: holding
  ebs_takes_off: false

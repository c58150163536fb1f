# The receiver's own pack fails while it is being served: 2 s into the lock it drains at 20 %/s
# to 4 %, below PX4's emergency level; with COM_LOW_BAT_ACT 2 its PX4 holds 5 s and then lands
# where it is. The EBS must not follow it down: it backs off and returns.
version: 1
name: receiver_lands_low_battery
description: Receiver battery fails 2 s into the lock; its PX4 lands it (COM_LOW_BAT_ACT 2).
tags: [px4]
seed: 44
vehicles:
  px4_params: {receiver: {COM_LOW_BAT_ACT: 2}}
faults:
- {kind: battery_drain, target: receiver, to_percent: 4.0, rate_percent_s: 20.0, when: {on_phase: lock, after_s: 2.0}}
expect:
  outcome: [returning, delivered]
  max_keepout_violations: 0

# A failing cell: 2 s into the transit the EBS's pack drains at 20 %/s down to 6 %, below PX4's
# critical level (BAT_CRIT_THR 7 %). With COM_LOW_BAT_ACT 3 PX4 holds 5 s (COM_FAIL_ACT_T) and
# returns; the EBS app sees its own abort level (safety.battery_abort_percent, 25 %) pass first
# and returns, or finds PX4 in charge and stops commanding. Either is a safe end; the receiver is
# told the service is off and holds.
version: 1
name: battery_failsafe_approach
description: EBS battery drains to 6 % during the transit; PX4's battery failsafe (COM_LOW_BAT_ACT 3).
tags: [px4]
seed: 43
vehicles:
  px4_params: {ebs: {COM_LOW_BAT_ACT: 3}}
faults:
- {kind: battery_drain, target: ebs, to_percent: 6.0, rate_percent_s: 20.0, when: {on_phase: transit, after_s: 2.0}}
expect:
  outcome: [returning, autopilot]
  max_keepout_violations: 0

# The EBS application crashes 3 s into the lock (SIGKILL: nothing of it runs) and systemd starts it
# again 4 s later. PX4's offboard-loss failsafe lands the vehicle where it is meanwhile (1 s
# without setpoints, COM_OBL_RC_ACT 0 without RC: land). The restarted app finds its vehicle
# flying, tells the receiver its journal names that the handoff is off (the receiver then holds,
# instead of waiting out its 900 s service timeout) and takes the vehicle home round it, from
# where the receiver's status says it is (or finds it landed).
version: 1
name: ebs_killed_in_lock
description: EBS app killed 3 s into the lock and restarted 4 s later, its vehicle in the air.
tags: [process]
seed: 41
faults:
- {kind: app_kill, target: ebs, when: {on_phase: lock, after_s: 3.0}, duration_s: 4.0}
expect:
  outcome: [returning, landed]
  max_keepout_violations: 0

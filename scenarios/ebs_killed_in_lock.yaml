# The EBS application crashes 3 s into the lock (SIGKILL: nothing of it runs) and systemd starts it
# again 4 s later. PX4's offboard-loss failsafe lands the vehicle where it is meanwhile (1 s
# without setpoints, COM_OBL_RC_ACT 0 without RC: land). The restarted app finds its vehicle
# flying, tells the receiver its journal names that the handoff is off and takes the vehicle home
# round it (or finds it landed). Then the receiver's request and status frames, recorded before
# the crash, are replayed at the new process: its persisted link state refuses them.
version: 1
name: ebs_killed_in_lock
description: EBS app killed 3 s into the lock, restarted 4 s later; the old frames replayed at it.
tags: [process, security]
seed: 41
faults:
- {kind: app_kill, target: ebs, when: {on_phase: lock, after_s: 3.0}, duration_s: 4.0}
- {kind: link_attack, target: ebs, rate_hz: 100, when: {on_phase: lock, after_s: 14.0}, duration_s: 15.0}
expect:
  outcome: [returning, landed]
  max_keepout_violations: 0

# The receiver application crashes 2 s into the lock (SIGKILL) and systemd starts it again 2 s
# later, its vehicle still holding in the air. The EBS gives the silent receiver up
# (link.peer_lost_s, 3 s: the restart takes longer) and backs off; the restarted app asks anew (a
# new request id) and is refused as busy: what it knew of the handoff is gone, so the EBS must
# not go on with it (a faster restart meets the same rule: a new request id from the receiver
# being served ends the service). It holds.
version: 1
name: receiver_restarted_in_lock
description: Receiver app killed 2 s into the lock and restarted 2 s later.
tags: [process]
seed: 49
faults:
- {kind: app_kill, target: receiver, when: {on_phase: lock, after_s: 2.0}, duration_s: 2.0}
expect:
  outcome: [returning, holding]
  max_keepout_violations: 0

# The issue's check of the physical handoff: the EBS camera is mounted 8 deg off in pitch from
# the calibrated mount. The EBS then locks onto a pose rotated 8 deg about the board, ~10 cm off
# the slide line: the slide ends miss each other and the battery must never count as delivered.
version: 1
name: mount_error_8deg
description: EBS camera pitched 8 deg off its calibrated mount; the battery falls or the EBS aborts.
seed: 6
camera: {mount_error_deg: [0.0, 8.0, 0.0]}
expect:
  outcome: [dropped, returning]

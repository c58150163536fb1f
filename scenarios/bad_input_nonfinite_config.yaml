# An integrator's mistake: the EBS app is started with a bad file (ebs_config: nonfinite). It must refuse
# before it connects or arms: one error line, exit 2, never off the ground. The receiver asks,
# hears nothing and holds.
version: 1
name: bad_input_nonfinite_config
description: EBS started with a bad file (ebs_config nonfinite); it refuses before arming.
tags: [badinput]
seed: 48
timeout_s: 90
inputs: {ebs_config: nonfinite}
expect:
  outcome: [holding]
  ebs_takes_off: false
  ebs_refuses_start: true

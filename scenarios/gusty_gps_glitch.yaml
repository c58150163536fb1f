# A 6 m/s gust and an EBS GPS glitch during the transit; vision takes over near the receiver.
version: 1
name: gusty_gps_glitch
description: Gust during the transit and a 3 m GPS step on the EBS; packet loss 10 % throughout.
seed: 5
wind: {speed_m_s: 2.0, from_direction_deg: 200.0, gust_sigma_m_s: 0.5}
link: {packet_loss: 0.1}
faults:
  - kind: gust
    when: {on_phase: transit, after_s: 2.0}
    duration_s: 3.0
    speed_m_s: 6.0
    from_direction_deg: 250.0
  - kind: gps_glitch
    target: ebs
    when: {on_phase: transit, after_s: 4.0}
    duration_s: 5.0
    offset_north_m: 3.0
  - kind: receiver_drift
    when: {on_phase: lock, after_s: 0.5}
    duration_s: 2.0
    east_m_s: 0.1
expect:
  outcome: delivered

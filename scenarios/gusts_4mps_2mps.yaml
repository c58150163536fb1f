# Beyond the paper: 4 m/s with 2 m/s gusts. Delivered, or a safe abort if the gate never sees the
# lock.
version: 1
name: gusts_4mps_2mps
description: 4 m/s wind with 2 m/s gust sigma; deliver or back off, never drop.
seed: 12
wind: {speed_m_s: 4.0, from_direction_deg: 270.0, gust_sigma_m_s: 2.0, gust_correlation_s: 2.0}
expect:
  outcome: [delivered, returning]

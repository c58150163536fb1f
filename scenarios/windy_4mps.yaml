# The paper's outdoor flights: ambient wind up to 4 m/s did not affect the transfer.
version: 1
name: windy_4mps
description: 4 m/s steady wind from the west with 1 m/s gusts; the handoff should still succeed.
seed: 1
wind: {speed_m_s: 4.0, from_direction_deg: 270.0, gust_sigma_m_s: 1.0, gust_correlation_s: 2.0}
camera: {glare_probability: 0.15}
expect:
  outcome: delivered

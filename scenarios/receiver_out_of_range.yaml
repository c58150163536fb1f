# A receiver 1.8 km away, beyond the EBS's 1.5 km service range: refuse, never take off.
version: 1
name: receiver_out_of_range
description: Receiver 1800 m north; the EBS must reject the request on the ground.
tags: [ci]
seed: 38
receiver_distance_m: 1800.0
expect: {outcome: rejected}

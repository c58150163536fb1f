"""The drone-to-drone link: signed MAVLink 2 TUNNEL frames carrying typed messages.

``messages`` (models) -> ``codec`` (payload bytes) -> ``framing``/``signing`` (verified frames)
-> ``transport`` (UDP, serial) -> ``session`` (acks, retries, health) -> ``conversation`` (the
receiver's and the EBS's handoff state machines). ``factory.build_session`` wires a session from
the config. See docs/link.md.
"""

"""The EBS and receiver missions: phases sequenced by one runner, written against small ports.

- ``ports``: what the missions need (Vehicle, PoseSource, MissionLink and its messages,
  PayloadPort, StatusTextSink); ``adapters``: the real modules behind those ports.
- ``runner``: the phase base class and the runner (transitions, timeouts, aborts, events);
  ``outcomes``: Outcome, SafeState, PhaseResult, MissionResult.
- ``ebs`` / ``ebs_context`` / ``ebs_phases``: the EBS service; ``verification``: request checks.
- ``receiver``: the receiver mission (``aerobridge receiver request`` runs it via ``service``).
- ``service``: wiring to MAVSDK, the link, the payload board and the camera (the CLI calls it);
  ``preflight``: ``aerobridge ebs check``.
- ``fakes``, ``simclock``: fakes of the link, payload and camera, and simulated time (tests).
"""

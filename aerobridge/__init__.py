"""AeroBridge: mid-air battery handoff between an EBS drone and a receiver drone."""

__version__ = "0.1.0"

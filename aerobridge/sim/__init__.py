"""Simulation: PX4-compatible vehicles, the world that steps them, payload boards, scenarios."""

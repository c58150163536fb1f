"""Errors of the simulated vehicle."""

from __future__ import annotations


class SimVehicleError(Exception):
    """Base of every simulated-vehicle error."""


class SimVehicleIoError(SimVehicleError):
    """The vehicle's MAVLink socket could not be opened or used (e.g. the port is taken)."""

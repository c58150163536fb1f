"""Commands of this module are added by its subsystem (see apps.py)."""

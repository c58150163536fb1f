"""Configuration: pydantic models (one section per subsystem), loaded from YAML or TOML."""

from aerobridge.config.loader import ConfigError, load_config
from aerobridge.config.models import AppConfig

__all__ = ["AppConfig", "ConfigError", "load_config"]

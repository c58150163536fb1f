"""Load an AppConfig from YAML or TOML, apply environment overrides, report errors by file and field.

Environment overrides: ``AEROBRIDGE__<SECTION>__<FIELD>=value`` (double underscores separate the
path, case-insensitive), e.g. ``AEROBRIDGE__FLIGHT__CONNECTION_URL=udpin://0.0.0.0:14541``. Values
are parsed as YAML scalars, so numbers and booleans keep their types.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from aerobridge.config.models import AppConfig

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

ENV_PREFIX = "AEROBRIDGE__"


class ConfigError(Exception):
    """A config file or override that cannot be used; the message names the file and the field."""


def _read_document(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read: {err.strerror or err}") from err
    try:
        if path.suffix.lower() == ".toml":
            data: Any = tomllib.loads(text)
        else:
            data = yaml.safe_load(text)
    except (yaml.YAMLError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(f"{path}: not valid {path.suffix.lstrip('.') or 'YAML'}: {err}") from err
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def _apply_env(data: dict[str, Any], environ: Mapping[str, str]) -> dict[str, str]:
    """Set each override in ``data``; returns dotted field path -> environment variable name."""
    applied: dict[str, str] = {}
    for key, raw in sorted(environ.items()):
        if not key.upper().startswith(ENV_PREFIX):
            continue
        parts = [p.lower() for p in key[len(ENV_PREFIX) :].split("__") if p]
        if not parts:
            continue
        node = data
        for part in parts[:-1]:
            child = node.get(part)
            if not isinstance(child, dict):
                child = {}
                node[part] = child
            node = child
        try:
            node[parts[-1]] = yaml.safe_load(raw) if raw != "" else ""
        except yaml.YAMLError:
            node[parts[-1]] = raw
        applied[".".join(parts)] = key
    return applied


def _format_validation(source: str, err: ValidationError, from_env: Mapping[str, str]) -> str:
    lines = [f"{source}: invalid config ({err.error_count()} error(s))"]
    for e in err.errors():
        field = ".".join(str(p) for p in e["loc"]) or "<root>"
        # A value the environment set is the operator's to fix there, not in the file.
        origin = f" from environment variable {from_env[field]}" if field in from_env else ""
        lines.append(f"  {field}: {e['msg']} (got {e.get('input')!r}{origin})")
    return "\n".join(lines)


def load_config(
    path: Path | None = None,
    environ: Mapping[str, str] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> AppConfig:
    """Load the effective config: defaults <- file <- overrides <- environment."""
    data: dict[str, Any] = _read_document(path) if path is not None else {}
    if overrides:
        _merge(data, dict(overrides))
    from_env = _apply_env(data, os.environ if environ is None else environ)
    try:
        return AppConfig.model_validate(data)
    except ValidationError as err:
        source = str(path) if path is not None else "<defaults+environment>"
        raise ConfigError(_format_validation(source, err, from_env)) from err


def _merge(dst: dict[str, Any], src: Mapping[str, Any]) -> None:
    for key, value in src.items():
        if isinstance(value, Mapping) and isinstance(dst.get(key), dict):
            _merge(dst[key], value)
        else:
            dst[key] = value

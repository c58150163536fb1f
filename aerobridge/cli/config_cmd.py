"""`aerobridge config show|schema`."""

from __future__ import annotations

import json
from pathlib import Path

import typer
import yaml

from aerobridge.cli.apps import config_app
from aerobridge.cli.common import ConfigOption, load_config_or_exit
from aerobridge.config import AppConfig


@config_app.command("show")
def show(
    config: Path | None = ConfigOption,
    as_json: bool = typer.Option(False, "--json", help="JSON instead of YAML"),
) -> None:
    """Print the effective config: defaults, then the file, then environment overrides."""
    cfg = load_config_or_exit(config)
    data = cfg.model_dump(mode="json")
    if as_json:
        typer.echo(json.dumps(data, indent=2))
    else:
        typer.echo(yaml.safe_dump(data, sort_keys=False).rstrip())


@config_app.command("schema")
def schema() -> None:
    """Print the config's JSON schema (for editors and validation)."""
    typer.echo(json.dumps(AppConfig.model_json_schema(), indent=2))

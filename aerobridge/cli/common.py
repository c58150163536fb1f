"""Helpers every command shares: config loading with exit code 2 on error, logging setup."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import NoReturn

import typer

from aerobridge.config import AppConfig, ConfigError, load_config
from aerobridge.log import configure_logging

EXIT_USAGE = 2

ConfigOption = typer.Option(
    None,
    "--config",
    "-c",
    help="Config file (YAML or TOML); AEROBRIDGE__SECTION__FIELD environment variables override",
    exists=False,
    dir_okay=False,
)


def fail(message: str, code: int = EXIT_USAGE) -> NoReturn:
    """Print a clear error on stderr and exit with ``code``."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def load_config_or_exit(path: Path | None) -> AppConfig:
    if path is not None and not path.exists():
        fail(f"{path}: no such config file")
    try:
        return load_config(path)
    except ConfigError as err:
        fail(str(err))


def setup_logging(cfg: AppConfig, name: str, flight_log: Path | None = None) -> Path:
    """Console logging at the configured level and a flight log; returns the flight log's path."""
    if flight_log is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        flight_log = cfg.log.flight_log_dir / f"{name}-{stamp}-{os.getpid()}.jsonl"
    configure_logging(cfg.log.level, flight_log)
    return flight_log

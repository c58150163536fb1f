"""The `aerobridge` command line. Command modules register themselves on the apps in ``apps``."""

from __future__ import annotations

import typer

from aerobridge import __version__
from aerobridge.cli import (  # noqa: F401  (imported for their commands)
    config_cmd,
    ebs_cmd,
    link_cmd,
    payload_cmd,
    receiver_cmd,
    sim_cmd,
    sim_vehicle_cmd,
    vision_cmd,
)
from aerobridge.cli.apps import app


def _version(value: bool) -> None:
    if value:
        typer.echo(f"aerobridge {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit"
    ),
) -> None:
    """Mid-air battery handoff between drones."""


def main() -> None:
    app()

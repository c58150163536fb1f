"""`aerobridge ebs run|check`: the EBS service and its pre-flight go/no-go check."""

from __future__ import annotations

import asyncio
from pathlib import Path

import typer

from aerobridge.cli.apps import ebs_app
from aerobridge.cli.common import (
    ConfigOption,
    fail,
    finite,
    load_config_or_exit,
    setup_logging,
    warn,
)

# The mission modules import every subsystem (MAVSDK, OpenCV, serial, the link); they are
# imported inside the commands so `aerobridge --help` and the other commands never pay for them.


@ebs_app.command("run")
def run(
    config: Path | None = ConfigOption,
    sorties: int | None = typer.Option(
        None,
        "--sorties",
        min=1,
        max=1000,
        help="Stop after this many sorties (default: serve until stopped)",
    ),
) -> None:
    """Serve battery requests: verify, fly, hand off, return. Ctrl-C / SIGTERM aborts safely.

    Exit code 0 when the service ended with every sortie completed, 1 after an abort.
    """
    from aerobridge.flight.errors import FlightError
    from aerobridge.hw.errors import PayloadError
    from aerobridge.link.errors import LinkError
    from aerobridge.missions.service import check_vision_inputs, run_ebs_service
    from aerobridge.vision.errors import VisionError

    cfg = load_config_or_exit(config)
    log_path = setup_logging(cfg, "ebs")
    typer.echo(f"flight log: {log_path}", err=True)
    try:
        note = asyncio.run(check_vision_inputs(cfg))
    except VisionError as err:  # a file or a calibration that cannot be flown: before arming
        fail(f"{type(err).__name__}: {err}", code=2)
    if note is not None:
        warn(note)
    try:
        result = asyncio.run(run_ebs_service(cfg, sorties))
    except (FlightError, PayloadError, LinkError, VisionError) as err:
        fail(f"{type(err).__name__}: {err}", code=1)
    typer.echo(
        f"ebs: {'completed' if result.completed else 'aborted'} in {result.safe_state.value}"
        + (f" ({result.reason})" if result.reason else "")
    )
    raise typer.Exit(0 if result.completed else 1)


@ebs_app.command("check")
def check(
    config: Path | None = ConfigOption,
    timeout_s: float = typer.Option(
        30.0, "--timeout", min=0.1, max=3600.0, callback=finite, help="Deadline per item (s)"
    ),
) -> None:
    """Pre-flight go/no-go: vehicle, battery, camera and calibration, payload and magazine, link.

    Prints one line per item; exit code 0 when nothing is NO-GO, 1 otherwise.
    """
    from aerobridge.missions.preflight import EbsPreflight, Verdict

    cfg = load_config_or_exit(config)
    setup_logging(cfg, "ebs-check")
    items = asyncio.run(EbsPreflight(cfg).run(timeout_s))
    width = max(len(i.name) for i in items)
    for item in items:
        typer.echo(f"[{item.verdict.value:>5}] {item.name:<{width}}  {item.detail}")
    go = all(i.verdict is not Verdict.NO_GO for i in items)
    typer.echo("GO" if go else "NO-GO")
    raise typer.Exit(0 if go else 1)

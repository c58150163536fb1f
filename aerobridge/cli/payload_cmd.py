"""`aerobridge sim payload` (a simulated board) and `aerobridge payload status|cycle` (bench)."""

from __future__ import annotations

import asyncio
import json
import signal
import sys
from pathlib import Path

import typer

from aerobridge.cli.apps import app, sim_app
from aerobridge.cli.common import ConfigOption, fail, load_config_or_exit
from aerobridge.clock import MonotonicClock
from aerobridge.config.payload import PayloadConfig
from aerobridge.hw.client import PayloadClient
from aerobridge.hw.errors import PayloadError
from aerobridge.log import configure_logging
from aerobridge.sim.payload_board import SimPayloadBoard
from aerobridge.sim.payload_clock import ScaledClock
from aerobridge.sim.payload_model import FAULT_NAMES, FaultPlan

payload_app = typer.Typer(
    help="The payload board (slide, magazine, IR): bench checks over serial.",
    no_args_is_help=True,
)
app.add_typer(payload_app, name="payload")

EXIT_PAYLOAD_FAULT = 1
_FAULT_OPTION = typer.Option(
    None,
    "--fault",
    help="Arm a fault (repeatable; byte faults take :RATE): " + ", ".join(sorted(FAULT_NAMES)),
)


@sim_app.command("payload")
def sim_payload(
    role: str = typer.Option(..., "--role", help="ebs or receiver"),
    listen: int = typer.Option(5700, "--listen", help="TCP port (0: any free port)"),
    host: str = typer.Option("127.0.0.1", "--host", help="Address to listen on"),
    seed: int = typer.Option(0, "--seed", help="Seed for timing jitter and byte faults"),
    fault: list[str] | None = _FAULT_OPTION,
    pty: bool = typer.Option(False, "--pty", help="Serve on a pty instead of TCP"),
    speed: float = typer.Option(
        1.0, "--speed", min=0.01, help="Board time per real second (mechanism runs N x faster)"
    ),
    log_level: str = typer.Option("info", "--log-level"),
) -> None:
    """Run a simulated payload board speaking the serial protocol; prints its URL on stdout."""
    faults = list(fault or [])
    if role not in ("ebs", "receiver"):
        fail(f"--role must be ebs or receiver, not {role!r}")
    try:
        FaultPlan.parse(faults)
    except ValueError as err:
        fail(str(err))
    configure_logging(log_level, console=sys.stderr)
    clock = ScaledClock(speed) if speed != 1.0 else MonotonicClock()
    asyncio.run(
        _serve(SimPayloadBoard(role, seed=seed, faults=faults, clock=clock), host, listen, pty)
    )


async def _serve(board: SimPayloadBoard, host: str, port: int, pty: bool) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        if pty:
            url = await board.serve_pty()
        else:
            url = f"socket://{host}:{await board.serve_tcp(host, port)}"
        typer.echo(url)
        sys.stdout.flush()
        await stop.wait()
    except OSError as err:
        fail(f"cannot listen: {err}")
    finally:
        await board.stop()


@payload_app.command("status")
def status(
    url: str | None = typer.Option(None, "--url", help="pyserial URL (default: config)"),
    config: Path | None = ConfigOption,
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output"),
) -> None:
    """Identify the board and print its status and raw sensors; exit 1 if it does not answer."""
    cfg = _payload_cfg(config, url)
    configure_logging("warning", console=sys.stderr)
    try:
        report = asyncio.run(_status(cfg))
    except PayloadError as err:
        typer.echo(f"error: {type(err).__name__}: {err}", err=True)
        raise typer.Exit(EXIT_PAYLOAD_FAULT) from err
    if as_json:
        typer.echo(json.dumps(report, indent=2))
    else:
        for key, value in report.items():
            typer.echo(f"{key:18} {value}")


async def _status(cfg: PayloadConfig) -> dict[str, object]:
    async with PayloadClient(cfg) as client:
        st = await client.status()
        sensors = await client.read_sensors()
        assert client.info is not None
        return {
            "url": cfg.url,
            "firmware": client.info.firmware,
            "role": client.info.role.name.lower(),
            "slot_count": client.info.slot_count,
            "boot_id": client.info.boot_id,
            "slide": st.slide.name.lower(),
            "slots_loaded": [i for i, full in enumerate(client.slots()) if full],
            "fault": st.fault.name.lower(),
            "busy": st.busy,
            "uptime_s": st.uptime_ms / 1000.0,
            "open_switch": sensors.open_switch,
            "closed_switch": sensors.closed_switch,
            "motor_current_ma": sensors.motor_current_ma,
        }


@payload_app.command("cycle")
def cycle(
    url: str | None = typer.Option(None, "--url", help="pyserial URL (default: config)"),
    slot: int | None = typer.Option(None, "--slot", help="EBS: dispense this slot (default: none)"),
    config: Path | None = ConfigOption,
) -> None:
    """Bench test: open the slide, optionally dispense one slot, close; exit 1 on any fault."""
    cfg = _payload_cfg(config, url)
    configure_logging("info", console=sys.stderr)
    try:
        asyncio.run(_cycle(cfg, slot))
    except PayloadError as err:
        typer.echo(f"error: {type(err).__name__}: {err}", err=True)
        raise typer.Exit(EXIT_PAYLOAD_FAULT) from err
    typer.echo("ok")


async def _cycle(cfg: PayloadConfig, slot: int | None) -> None:
    async with PayloadClient(cfg) as client:
        try:
            await client.open_slide()
            if slot is not None:
                await client.dispense(slot)
        finally:
            # Closing is always attempted, whatever went wrong before.
            await client.close_slide()


def _payload_cfg(config: Path | None, url: str | None) -> PayloadConfig:
    cfg = load_config_or_exit(config).payload
    return cfg.model_copy(update={"url": url}) if url else cfg

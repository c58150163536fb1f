"""scripts/fly_plain_mavsdk.py (MAVSDK only, none of our code) flies the simulated vehicle."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

from aerobridge.sim.px4_modes import Px4Mode
from aerobridge.sim.vehicle import SimVehicle

from .conftest import fast_params, free_udp_port

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "fly_plain_mavsdk.py"


async def test_plain_mavsdk_script_flies_a_full_card() -> None:
    port = free_udp_port()
    vehicle = SimVehicle(
        instance=0, listen_port=0, target=("127.0.0.1", port), params=fast_params(), seed=4
    )
    await vehicle.start()
    modes: set[Px4Mode] = set()
    peak_alt_m = 0.0
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        str(SCRIPT),
        "--url",
        f"udpin://127.0.0.1:{port}",
        "--timeout-s",
        "75",
        "--altitude-m",
        "2.5",
        "--offboard-s",
        "2",
        "--goto-north-m",
        "3",
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
    )
    try:
        communicate = asyncio.ensure_future(proc.communicate())
        while not communicate.done():
            # Record what the vehicle really did while the script runs.
            modes.add(vehicle.truth.mode)
            peak_alt_m = max(peak_alt_m, float(-vehicle.truth.p_ned_m[2]))
            await asyncio.wait({communicate}, timeout=0.05)
        _, stderr = communicate.result()
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
        await vehicle.stop()
    log = stderr.decode(errors="replace")
    assert proc.returncode == 0, log[-3000:]
    assert "success" in log
    assert {Px4Mode.TAKEOFF, Px4Mode.OFFBOARD, Px4Mode.HOLD, Px4Mode.RTL} <= modes
    assert peak_alt_m > 1.5
    assert not vehicle.truth.armed and not vehicle.truth.in_air

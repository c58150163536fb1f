"""The orchestrator: world, camera, boards and relay up, two app processes launched with their own
configs and supervised, the summary assembled from their flight logs and the world's truth."""

from __future__ import annotations

import json
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path

import yaml

from aerobridge.config import load_config
from aerobridge.sim.orchestrate import RunContext, SimOptions, run_sim
from aerobridge.sim.scenario import Scenario

# A stand-in for an app process: reads its config like the real one, writes a flight log with
# the events the real missions write, and exits. Lets the supervision be tested on its own.
STAND_IN = textwrap.dedent(
    """
    import json, sys, time
    from pathlib import Path
    import yaml
    cfg = yaml.safe_load(Path(sys.argv[1]).read_text())
    role = cfg["role"]
    out = Path(cfg["log"]["flight_log_dir"]); out.mkdir(parents=True, exist_ok=True)
    log = (out / f"{role}-standin.jsonl").open("w")
    def ev(name, **kw):
        log.write(json.dumps({"event": name, "t_mono_s": time.monotonic(), **kw}) + "\\n")
        log.flush()
    for phase in (["transit", "lock", "handoff"] if role == "ebs" else ["request", "hold_for_service"]):
        ev("phase.entered", phase=phase)
        time.sleep(0.3)
        ev("phase.exited", phase=phase, result="success")
    ev("mission.completed", safe_state="returning" if role == "ebs" else "holding")
    """
)


def _commands(script: Path) -> Callable[[Path, Path, RunContext], tuple[list[str], list[str]]]:
    def build(ebs_cfg: Path, rec_cfg: Path, ctx: RunContext) -> tuple[list[str], list[str]]:
        assert ctx.ports["camera"] > 0
        return [sys.executable, str(script), str(ebs_cfg)], [
            sys.executable,
            str(script),
            str(rec_cfg),
        ]

    return build


async def test_run_supervises_apps_and_assembles_the_summary(tmp_path: Path) -> None:
    script = tmp_path / "standin.py"
    script.write_text(STAND_IN)
    run_dir = tmp_path / "run"
    lines: list[str] = []
    result = await run_sim(
        SimOptions(
            scenario=Scenario(timeout_s=60.0),
            run_dir=run_dir,
            free_ports=True,
            app_commands=_commands(script),
            end_grace_s=2.0,
            progress=lines.append,
        )
    )
    s = result.summary
    # The stand-ins say delivered, but no battery ever left the magazine: the world says no.
    assert s["app_outcome"] == "delivered"
    assert s["outcome"] == "not_delivered"
    assert result.exit_code == 1
    assert [p["name"] for p in s["phases"] if p["source"].startswith("ebs")] == [
        "transit",
        "lock",
        "handoff",
    ]
    assert s["transfer_s"] is None  # no slide went open -> closed
    assert s["handoff_phase_s"] is not None and s["handoff_phase_s"] > 0.2
    b = s["batteries"]
    assert (b["start"], b["dispensed"], b["received"], b["dropped"]) == (3, 0, 0, 0)
    assert b["conserved"] and not b["receiver_ir"]
    assert s["exit_codes"] == {"ebs": 0, "receiver": 0}
    assert s["keepout_violations"] == 0
    assert s["lock_error_m"]["mean"] is not None  # from the world's truth during "handoff"
    assert {"wall_s", "min_separation_m", "lock_yaw_error_deg"} <= set(s)
    assert (run_dir / "index.html").is_file()
    assert json.loads((run_dir / "summary.json").read_text())["outcome"] == "not_delivered"
    assert s["sim_speed"]["prefly_sim_s"] > 3.0  # the receiver took off on simulated time
    assert any("dist=" in line for line in lines)
    # The configs the apps got are valid AppConfig documents pointing at the simulated parts.
    ebs = load_config(run_dir / "ebs.yaml", environ={})
    rec = load_config(run_dir / "receiver.yaml", environ={})
    assert ebs.camera.source.startswith("sim://127.0.0.1:")
    assert ebs.payload.url.startswith("socket://127.0.0.1:")
    assert rec.link.peer_address != ebs.link.peer_address
    assert yaml.safe_load((run_dir / "ebs.yaml").read_text())["role"] == "ebs"


async def test_external_vehicles_mode_runs_without_a_world(tmp_path: Path) -> None:
    """Two MAVLink vehicles outside the run (here SimVehicles standing in for PX4 SITL) feed the
    camera's pose stream; the apps' configs point at the given MAVSDK URLs; no ground truth."""
    from aerobridge.sim.orchestrate import free_port
    from aerobridge.sim.vehicle import SimVehicle

    gcs = free_port()
    vehicles = [SimVehicle(i, listen_port=0, target=("127.0.0.1", gcs), seed=i) for i in (0, 1)]
    for v in vehicles:
        await v.start()
    try:
        result = await run_sim(
            SimOptions(
                scenario=Scenario(timeout_s=3.0),
                run_dir=tmp_path,
                external_vehicles=("udpin://0.0.0.0:14990", "udpin://0.0.0.0:14991"),
                camera_mavlink_url=f"udpin:127.0.0.1:{gcs}",
                launch_apps=False,
            )
        )
    finally:
        for v in vehicles:
            await v.stop()
    ebs = load_config(tmp_path / "ebs.yaml", environ={})
    rec = load_config(tmp_path / "receiver.yaml", environ={})
    assert ebs.flight.connection_url == "udpin://0.0.0.0:14990"
    assert rec.flight.connection_url == "udpin://0.0.0.0:14991"
    assert not (tmp_path / "world-truth.jsonl").exists()
    assert result.summary["lock_error_m"]["mean"] is None
    assert result.summary["transfer_lock_error_m"]["mean"] is None
    assert result.exit_code == 1  # nothing delivered without the apps


# An EBS stand-in that opens both slides and dispenses, wherever the drones are (the EBS still on
# the ground, the receiver hovering 20 m away), then claims the battery delivered.
DISPENSER = textwrap.dedent(
    """
    import asyncio, json, sys, time
    from pathlib import Path
    import yaml
    from aerobridge.config.payload import PayloadConfig
    from aerobridge.hw.client import PayloadClient
    cfg = yaml.safe_load(Path(sys.argv[1]).read_text())
    role = cfg["role"]
    out = Path(cfg["log"]["flight_log_dir"]); out.mkdir(parents=True, exist_ok=True)
    log = (out / f"{role}-standin.jsonl").open("w")
    def ev(name, **kw):
        log.write(json.dumps({"event": name, "t_mono_s": time.monotonic(), **kw}) + "\\n")
        log.flush()
    async def main():
        if role != "ebs":
            ev("phase.entered", phase="request")
            await asyncio.sleep(4.0)
            ev("mission.completed", safe_state="holding")
            return
        rec = yaml.safe_load(Path(sys.argv[1]).with_name("receiver.yaml").read_text())
        clients = [PayloadClient(PayloadConfig(), url=c["payload"]["url"]) for c in (cfg, rec)]
        for c in clients:
            await c.connect()
        ev("phase.entered", phase="handoff")
        ev("payload.slide.opening")
        await asyncio.gather(*(c.open_slide() for c in clients))
        await clients[0].dispense(0)
        await asyncio.sleep(1.5)
        await asyncio.gather(*(c.close_slide() for c in clients))
        ev("payload.slide.closed")
        ev("phase.exited", phase="handoff", result="success")
        ev("mission.completed", safe_state="landed")
        for c in clients:
            await c.close()
    asyncio.run(main())
    """
)


async def test_a_battery_dispensed_far_from_the_receiver_falls(tmp_path: Path) -> None:
    """The old world handed the battery over whenever the receiver's slide was open; now it
    falls, the receiver's IR never sees it, and the run is ``dropped`` whatever the apps say."""
    script = tmp_path / "dispenser.py"
    script.write_text(DISPENSER)
    result = await run_sim(
        SimOptions(
            scenario=Scenario(timeout_s=60.0),
            run_dir=tmp_path / "run",
            free_ports=True,
            app_commands=_commands(script),
            end_grace_s=10.0,
            html_report=False,
        )
    )
    s = result.summary
    assert s["app_outcome"] == "delivered"
    assert s["outcome"] == "dropped" and result.exit_code == 1
    b = s["batteries"]
    assert (b["start"], b["dispensed"], b["received"], b["dropped"], b["magazine"]) == (
        3,
        1,
        0,
        1,
        2,
    )
    assert b["conserved"] and not b["receiver_ir"]
    assert b["drops"][0]["reason"] in ("gap", "overlap", "above", "below", "lateral", "yaw")
    assert s["transfer_lock_error_m"]["end"] == "dropped"
    assert s["transfer_s"] is not None  # this slide did go open -> closed
    assert not (tmp_path / "run" / "index.html").exists()


def test_free_ports_are_never_ones_the_kernel_hands_out_nor_given_twice() -> None:
    """A port named in an app's config is bound only seconds later; an ephemeral one could be
    taken meanwhile by anything binding port 0 (the link relay did: "Address already in use")."""
    import socket

    from aerobridge.sim.orchestrate_parts import _ephemeral_low, free_port

    ports = [free_port() for _ in range(50)] + [free_port(socket.SOCK_STREAM) for _ in range(10)]
    assert len(set(ports)) == len(ports)
    assert all(20000 <= p < _ephemeral_low() for p in ports)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))  # what the relay does
        assert s.getsockname()[1] not in ports

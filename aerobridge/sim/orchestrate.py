"""``aerobridge sim``: the whole simulated handoff, the two companion apps as separate processes.

What it starts, in order:
1. the world: two ``SimVehicle``s on PX4 SITL's ports (EBS instance 0, receiver instance 1), or
   nothing when ``external_vehicles`` names two MAVLink vehicles (e.g. PX4 SITL instances);
2. the EBS camera server (``sim://127.0.0.1:PORT``), posed from the world's truth or from the
   external vehicles' telemetry (a second MAVLink stream, by default PX4's GCS port 14550);
3. the two payload boards on ``socket://`` ports, joined so a dispensed battery lands on the
   receiver's slide; a UDP relay between the two link sockets (packet loss, link loss);
4. one config file per app, then ``aerobridge ebs run`` and ``aerobridge receiver request`` as
   child processes with those configs, exactly as on the two companion computers.

It shows live progress (phase, distance, lock error), applies the scenario's faults, ends when
the handoff is delivered or aborted (or on the timeout), stops what it started, and writes the
flight logs, the truth log and the report into the run directory.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import shutil
import signal
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from aerobridge.config import AppConfig
from aerobridge.geometry import GeoPoint, geodetic_from_ned
from aerobridge.log import get_logger
from aerobridge.report.html import write_report
from aerobridge.report.summary import ABORTED_EVENT, COMPLETED_EVENT, outcome_of, phase_spans
from aerobridge.sim import dynamics as dyn
from aerobridge.sim.camera_server import (
    MavlinkPoseSource,
    PoseSource,
    SimCameraServer,
    WorldPoseSource,
    geometry_from_config,
)
from aerobridge.sim.scenario import Scenario
from aerobridge.sim.vehicle import DEFAULT_HOME, SimVehicle, SimVehicleParams
from aerobridge.sim.vehicle_sensors import GpsErrorParams
from aerobridge.sim.world import World, WorldParams
from aerobridge.sim.world_faults import FaultScheduler, FaultTargets
from aerobridge.sim.world_link_relay import LinkRelay

_log = get_logger("sim.orchestrate")

EBS_SYSID = 1
EXIT_WAIT_S = 10.0
RECEIVER_SYSID = 2


class SimRunError(Exception):
    """The simulation could not be set up (ports, configs, processes)."""


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass(frozen=True)
class SimOptions:
    scenario: Scenario
    run_dir: Path
    external_vehicles: tuple[str, str] | None = None  # MAVSDK URLs for the EBS and receiver apps
    camera_mavlink_url: str = "udpin:0.0.0.0:14550"
    # PX4 SITL's ports (MAVSDK listens on 14540+i) unless asked for free ones (tests, parallel).
    free_ports: bool = False
    launch_apps: bool = True
    app_commands: Callable[[Path, Path, RunContext], tuple[list[str], list[str]]] | None = None
    # After one app has finished, how long the other may take to finish too (the EBS returns).
    end_grace_s: float = 90.0
    progress: Callable[[str], None] | None = None
    origin: GeoPoint = DEFAULT_HOME
    calibration_file: Path | None = None  # the EBS camera's; None: the built-in default
    board_file: Path | None = None  # the receiver's board; None: the paper's CMP board


@dataclass
class RunContext:
    """What the run set up, for the app command builder and the summary."""

    run_dir: Path
    ebs_config: Path
    receiver_config: Path
    receiver_position: GeoPoint
    receiver_yaw_deg: float
    ports: dict[str, int] = field(default_factory=dict)


@dataclass
class RunResult:
    summary: dict[str, Any]
    report: Path | None
    exit_code: int


def default_app_commands(
    ebs_config: Path, receiver_config: Path, ctx: RunContext
) -> tuple[list[str], list[str]]:
    """The two apps, started with this interpreter (the same installation)."""
    py = [sys.executable, "-m", "aerobridge"]
    ebs = [*py, "ebs", "run", "--config", str(ebs_config), "--sorties", "1"]  # one, then end
    receiver = [*py, "receiver", "request", "--config", str(receiver_config)]
    return ebs, receiver


# --- configs ----------------------------------------------------------------------------------


def app_config_docs(
    run_dir: Path,
    ebs_flight_url: str,
    receiver_flight_url: str,
    camera_url: str,
    ebs_payload_url: str,
    receiver_payload_url: str,
    ebs_link_port: int,
    receiver_link_port: int,
    relay_for_ebs: int,
    relay_for_receiver: int,
    key_file: Path,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The two companion computers' config documents (validated before they are written)."""
    fleet = [EBS_SYSID, RECEIVER_SYSID]

    def link(port: int, relay: int, name: str) -> dict[str, Any]:
        return {
            "url": f"udp://127.0.0.1:{port}",
            "peer_address": f"127.0.0.1:{relay}",
            "key_file": str(key_file),
            "state_file": str(run_dir / f"{name}-link-state.json"),
            "fleet_system_ids": fleet,
            "peer_system_id": EBS_SYSID,
        }

    ebs = {
        "version": 1,
        "role": "ebs",
        "flight": {"connection_url": ebs_flight_url},
        "camera": {"source": camera_url},
        "payload": {"url": ebs_payload_url},
        "link": link(ebs_link_port, relay_for_ebs, "ebs"),
        "mission": {"system_id": EBS_SYSID},
        "log": {"flight_log_dir": str(run_dir / "ebs")},
    }
    receiver = {
        "version": 1,
        "role": "receiver",
        "flight": {"connection_url": receiver_flight_url},
        "payload": {"url": receiver_payload_url},
        "link": link(receiver_link_port, relay_for_receiver, "receiver"),
        "mission": {"system_id": RECEIVER_SYSID},
        "log": {"flight_log_dir": str(run_dir / "receiver")},
    }
    for doc in (ebs, receiver):
        AppConfig.model_validate(doc)
    return ebs, receiver


# --- log tailing ------------------------------------------------------------------------------


class LogTail:
    """New events of the JSON-lines files in a folder, as they are written."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self._offsets: dict[Path, int] = {}

    def files(self) -> list[Path]:
        return sorted(self.folder.glob("*.jsonl")) if self.folder.exists() else []

    def poll(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        for path in self.files():
            offset = self._offsets.get(path, 0)
            with path.open("rb") as fh:
                fh.seek(offset)
                data = fh.read()
            end = data.rfind(b"\n")
            if end < 0:
                continue
            self._offsets[path] = offset + end + 1
            for line in data[: end + 1].splitlines():
                with contextlib.suppress(json.JSONDecodeError, UnicodeDecodeError):
                    event = json.loads(line)
                    if isinstance(event, dict):
                        out.append(event)
        return out


# --- the run ----------------------------------------------------------------------------------


def _popcount(mask: int) -> int:
    return bin(mask).count("1")


def _world_vehicles(
    scenario: Scenario, origin: GeoPoint, free_ports: bool
) -> tuple[dict[str, SimVehicle], dict[str, int]]:
    gps = GpsErrorParams(
        sigma_horizontal_m=scenario.gps.sigma_horizontal_m,
        sigma_vertical_m=scenario.gps.sigma_vertical_m,
    )
    starts = {"ebs": scenario.vehicles.ebs, "receiver": scenario.receiver_start()}
    vehicles: dict[str, SimVehicle] = {}
    ports: dict[str, int] = {}
    for instance, (name, start) in enumerate(starts.items()):
        params = SimVehicleParams(
            gps=gps,
            gps_error=scenario.gps.sigma_horizontal_m > 0 or scenario.gps.sigma_vertical_m > 0,
            initial_yaw_deg=start.yaw_deg,
            px4_params=(
                {"MIS_TAKEOFF_ALT": scenario.vehicles.receiver_hover_altitude_m}
                if name == "receiver"
                else {}
            ),
        )
        home = geodetic_from_ned(np.array([start.north_m, start.east_m, 0.0]), origin)
        mavsdk_port = free_port() if free_ports else 14540 + instance
        listen = free_port() if free_ports else 14580 + instance
        ports[f"{name}_mavsdk"] = mavsdk_port
        vehicles[name] = SimVehicle(
            instance=instance,
            home=home,
            origin=origin,
            listen_port=listen,
            target=("127.0.0.1", mavsdk_port),
            params=params,
            seed=scenario.seed * 10 + instance,
            run_physics=False,
        )
    return vehicles, ports


async def _prefly_receiver(
    world: World, vehicle: SimVehicle, altitude_m: float, timeout_s: float
) -> None:
    """The receiver is already on its mission, hovering, when it asks for a battery."""
    deadline = time.monotonic() + timeout_s
    while not vehicle.arming_inputs().home_set:
        if time.monotonic() > deadline:
            raise SimRunError("receiver: no GPS fix / home in time")
        await asyncio.sleep(0.05)
    vehicle.autopilot.arm(vehicle.sim_time_s(), True, False, vehicle.arming_inputs())
    vehicle.autopilot.takeoff(vehicle.sim_time_s())
    home_down = float(vehicle.truth.p_ned_m[2])
    target = home_down - altitude_m
    while (
        abs(float(vehicle.truth.p_ned_m[2]) - target) > 0.3
        or abs(float(vehicle.truth.v_ned_m_s[2])) > 0.2
    ):
        if time.monotonic() > deadline:
            raise SimRunError("receiver: did not reach its hover altitude in time")
        await asyncio.sleep(0.1)


async def _stop_process(proc: asyncio.subprocess.Process, name: str) -> None:
    """SIGINT (the apps' clean shutdown), then SIGTERM, then SIGKILL: only our own children."""
    for sig, wait_s in ((signal.SIGINT, 15.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        if proc.returncode is not None:
            return
        _log.info("sim.process.signal", name=name, pid=proc.pid, signal=sig.name)
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(sig)
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(proc.wait(), timeout=wait_s)
    if proc.returncode is None:
        _log.warning("sim.process.unstoppable", name=name, pid=proc.pid)


def _progress_line(
    t_s: float, phases: dict[str, str], world: World | None, pose_source: PoseSource | None
) -> str:
    dist = lock = "   -- "
    if world is not None and world.latest is not None and world.latest.separation_m is not None:
        dist = f"{world.latest.separation_m:6.2f}"
        if world.latest.lock_error_m is not None:
            lock = f"{100 * world.latest.lock_error_m:6.1f}"
    elif pose_source is not None:
        poses = pose_source.poses()
        if poses is not None:
            dist = f"{float(np.linalg.norm(poses[0].p_ned_m - poses[1].p_ned_m)):6.2f}"
    return (
        f"t={t_s:6.1f}s  ebs:{phases.get('ebs', '-'):<14} receiver:{phases.get('receiver', '-'):<14}"
        f" dist={dist} m  lock_err={lock} cm"
    )


def _clear_previous_run(run_dir: Path) -> None:
    """A reused ``--report DIR`` must not mix an earlier run's logs into this run's summary."""
    for sub in ("ebs", "receiver"):
        shutil.rmtree(run_dir / sub, ignore_errors=True)
    for stale in ("world-truth.jsonl", "ebs.out", "receiver.out"):
        (run_dir / stale).unlink(missing_ok=True)


async def run_sim(opts: SimOptions) -> RunResult:
    """Run one simulated handoff end to end; never leaves a process or socket behind."""
    t_wall0 = time.monotonic()
    sc = opts.scenario
    # Absolute: the apps run with the run directory as their working directory.
    run_dir = opts.run_dir.resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    _clear_previous_run(run_dir)
    say = opts.progress or (lambda _line: None)
    stop_world = asyncio.Event()
    tasks: list[asyncio.Task[Any]] = []
    procs: dict[str, asyncio.subprocess.Process] = {}
    world: World | None = None
    camera: SimCameraServer | None = None
    mav_source: MavlinkPoseSource | None = None
    relay: LinkRelay | None = None
    boards: dict[str, Any] = {}
    vehicles: dict[str, SimVehicle] = {}
    truth_path = run_dir / "world-truth.jsonl"
    outcome: str | None = None
    exit_codes: dict[str, int | None] = {}
    batteries: dict[str, int | None] = {}
    try:
        # 1. the world or the external vehicles
        ports: dict[str, int] = {}
        receiver_start = sc.receiver_start()
        hover = sc.vehicles.receiver_hover_altitude_m
        receiver_geo = geodetic_from_ned(
            np.array([receiver_start.north_m, receiver_start.east_m, -hover]), opts.origin
        )
        pose_source: PoseSource
        if opts.external_vehicles is None:
            vehicles, ports = _world_vehicles(sc, opts.origin, opts.free_ports)
            wind = dyn.WindParams(
                steady_ned_m_s=sc.wind.steady_ned_m_s(),
                gust_sigma_m_s=sc.wind.gust_sigma_m_s,
                gust_sigma_vertical_m_s=0.3 * sc.wind.gust_sigma_m_s,
                gust_correlation_s=sc.wind.gust_correlation_s,
            )
            world = World(vehicles, wind, sc.seed, WorldParams(), truth_log=truth_path)
            for v in vehicles.values():
                await v.start()
            tasks.append(asyncio.create_task(world.run(stop_world), name="sim-world"))
            pose_source = WorldPoseSource(world)
            ebs_url = f"udpin://0.0.0.0:{ports['ebs_mavsdk']}"
            receiver_url = f"udpin://0.0.0.0:{ports['receiver_mavsdk']}"
        else:
            ebs_url, receiver_url = opts.external_vehicles
            mav_source = MavlinkPoseSource(opts.camera_mavlink_url, EBS_SYSID, RECEIVER_SYSID)
            mav_source.start()
            pose_source = mav_source

        # 2. the camera
        # The camera sees through the very files the EBS app is configured with.
        camera_doc: dict[str, Any] = {}
        if opts.calibration_file is not None:
            camera_doc["camera"] = {"calibration_file": str(opts.calibration_file.resolve())}
        if opts.board_file is not None:
            camera_doc["vision"] = {"board_file": str(opts.board_file.resolve())}
        geometry = geometry_from_config(
            AppConfig.model_validate(camera_doc), WorldParams().board_offset_body_m
        )
        camera = SimCameraServer(pose_source, geometry, sc.camera, seed=sc.seed)
        ports["camera"] = await camera.start()

        # 3. payload boards and the link relay
        from aerobridge.sim.payload_board import SimPayloadBoard, link_boards

        initial_faults: dict[str, list[str]] = {"ebs": [], "receiver": []}
        for name in ("ebs", "receiver"):
            board = SimPayloadBoard(
                name, seed=sc.seed * 10 + len(boards), faults=initial_faults[name]
            )
            await board.start()
            ports[f"{name}_payload"] = await board.serve_tcp("127.0.0.1", 0)
            boards[name] = board
        link_boards(boards["ebs"], boards["receiver"])
        batteries["ebs_magazine_before"] = _popcount(boards["ebs"].model.phys_mask)
        ports["ebs_link"], ports["receiver_link"] = free_port(), free_port()
        relay = LinkRelay(
            ("127.0.0.1", ports["ebs_link"]), ("127.0.0.1", ports["receiver_link"]), seed=sc.seed
        )
        ports["relay_for_ebs"], ports["relay_for_receiver"] = await relay.start()
        relay.packet_loss = sc.link.packet_loss
        relay.latency_s = sc.link.latency_ms / 1000.0

        # 4. configs
        from aerobridge.link.keys import generate_key, write_key_file

        key_file = run_dir / "fleet.key"
        if not key_file.exists():
            write_key_file(key_file, generate_key())
        ebs_doc, rec_doc = app_config_docs(
            run_dir,
            ebs_url,
            receiver_url,
            camera.url,
            f"socket://127.0.0.1:{ports['ebs_payload']}",
            f"socket://127.0.0.1:{ports['receiver_payload']}",
            ports["ebs_link"],
            ports["receiver_link"],
            ports["relay_for_ebs"],
            ports["relay_for_receiver"],
            key_file,
        )
        for section, fields in camera_doc.items():
            ebs_doc.setdefault(section, {}).update(fields)
        AppConfig.model_validate(ebs_doc)
        ebs_cfg, rec_cfg = run_dir / "ebs.yaml", run_dir / "receiver.yaml"
        ebs_cfg.write_text(yaml.safe_dump(ebs_doc, sort_keys=False), encoding="utf-8")
        rec_cfg.write_text(yaml.safe_dump(rec_doc, sort_keys=False), encoding="utf-8")
        ctx = RunContext(run_dir, ebs_cfg, rec_cfg, receiver_geo, receiver_start.yaw_deg, ports)
        say(f"world up: ports {ports}")

        if world is not None:
            say("receiver taking off to its hover altitude")
            await _prefly_receiver(world, vehicles["receiver"], hover, timeout_s=60.0)

        # 5. faults, apps, supervision
        t_run0 = time.monotonic()
        scheduler = FaultScheduler(
            sc.faults,
            FaultTargets(
                camera=camera.faults,
                relay=relay,
                world=world,
                vehicles=vehicles,
                boards=boards,
                base_packet_loss=sc.link.packet_loss,
            ),
            on_event=(lambda ev, f: world.log_event(ev, **f)) if world is not None else None,
        )
        tails = {"ebs": LogTail(run_dir / "ebs"), "receiver": LogTail(run_dir / "receiver")}
        if opts.launch_apps:
            builder = opts.app_commands or default_app_commands
            ebs_cmd, rec_cmd = builder(ebs_cfg, rec_cfg, ctx)
            env = {**os.environ, "PYTHONUNBUFFERED": "1"}
            for name, cmd in (("ebs", ebs_cmd), ("receiver", rec_cmd)):
                out = (run_dir / f"{name}.out").open("wb")
                procs[name] = await asyncio.create_subprocess_exec(
                    *cmd, stdout=out, stderr=asyncio.subprocess.STDOUT, env=env, cwd=run_dir
                )
                out.close()
                _log.info("sim.process.started", name=name, pid=procs[name].pid, cmd=cmd)
        phases_now: dict[str, str] = {}
        first_entry: dict[str, float] = {}
        finished: dict[str, float] = {}  # app -> when it logged its mission's end
        served = False
        last_progress = 0.0
        timed_out = False
        while True:
            now = time.monotonic()
            t_run = now - t_run0
            for name, tail in tails.items():
                for e in tail.poll():
                    event, phase = e.get("event"), e.get("phase")
                    if isinstance(phase, str) and str(event).endswith(".phase"):
                        phases_now[name] = phase  # e.g. link.receiver.phase: display only
                    if event == "phase.entered" and isinstance(phase, str):
                        phases_now[name] = phase
                        first_entry.setdefault(phase, t_run)
                        served = served or phase in ("handoff", "back_off")
                        # The EBS service loops: back to waiting after a sortie is its end here.
                        if name == "ebs" and phase == "wait_request" and served:
                            finished.setdefault(name, now)
                    if event in (COMPLETED_EVENT, ABORTED_EVENT) or (
                        isinstance(e.get("outcome"), str) and str(event).startswith("mission.")
                    ):
                        finished.setdefault(name, now)
            scheduler.update(t_run, first_entry)
            if now - last_progress >= 0.5:
                last_progress = now
                say(_progress_line(t_run, phases_now, world, pose_source))
            running = [n for n, p in procs.items() if p.returncode is None]
            if opts.launch_apps and not running:
                break
            for name, proc in procs.items():
                if proc.returncode is not None:
                    finished.setdefault(name, now)
            if opts.launch_apps and "ebs" in finished and "receiver" in finished:
                # Both missions have ended: give the processes a moment to exit by themselves.
                if now - max(finished.values()) > EXIT_WAIT_S:
                    break
            if finished and running and now - min(finished.values()) > opts.end_grace_s:
                break
            if t_run > sc.timeout_s:
                timed_out = True
                break
            if not opts.launch_apps and t_run > min(sc.timeout_s, 5.0):
                break
            await asyncio.sleep(0.1)
        for name, proc in procs.items():
            await _stop_process(proc, name)
            exit_codes[name] = proc.returncode
        batteries["ebs_magazine_after"] = _popcount(boards["ebs"].model.phys_mask)
        batteries["receiver_received"] = _popcount(boards["receiver"].model.phys_mask)
        if world is not None:
            world.log_event(
                "world.end",
                keepout_violations=world.keepout_violations,
                min_separation_m=world.min_separation_m,
            )
        logs = [*tails["ebs"].files(), *tails["receiver"].files()]
        outcome = _decide_outcome(logs, exit_codes, timed_out)
    finally:
        stop_world.set()
        for proc in procs.values():
            if proc.returncode is None:
                await _stop_process(proc, "child")
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.wait_for(task, timeout=2.0)
        if camera is not None:
            await camera.stop()
        if mav_source is not None:
            mav_source.close()
        for board in boards.values():
            await board.stop()
        if relay is not None:
            relay.close()
        for v in vehicles.values():
            await v.stop()
        if world is not None:
            world.close()

    logs = [
        *sorted((run_dir / "ebs").glob("*.jsonl")),
        *sorted((run_dir / "receiver").glob("*.jsonl")),
    ]
    if truth_path.exists():
        logs.append(truth_path)
    extra: dict[str, Any] = {
        "outcome": outcome,
        "expected_outcome": sc.expect.outcome,
        "as_expected": outcome == sc.expect.outcome,
        "scenario": sc.name,
        "seed": sc.seed,
        "batteries": batteries,
        "exit_codes": exit_codes,
        "link_relay": {"forwarded": relay.stats.forwarded, "dropped": relay.stats.dropped}
        if relay is not None
        else None,
        "wall_s": round(time.monotonic() - t_wall0, 2),
    }
    if world is not None:
        extra["keepout_violations"] = world.keepout_violations
        extra["min_separation_m"] = world.min_separation_m
    report, data = write_report(logs, run_dir, extra)
    return RunResult(data, report, 0 if outcome == "delivered" else 1)


def _decide_outcome(logs: list[Path], exit_codes: dict[str, int | None], timed_out: bool) -> str:
    from aerobridge.report.summary import load_sources

    sources = load_sources(logs)
    reported = outcome_of(sources)
    if reported is not None:
        return reported
    for s in sources:
        spans = phase_spans(s)
        if spans and spans[-1].name in ("delivered", "done", "complete"):
            return "delivered"
    if timed_out:
        return "timeout"
    rec = exit_codes.get("receiver")
    if rec == 0:
        return "delivered"
    if rec == 3:
        return "rejected"
    return "aborted" if exit_codes else "no_apps"

"""The pieces ``aerobridge sim`` is built from: ports, the apps' configs, log tailing, the world's
vehicles, the receiver's pre-flight, stopping children. Split from ``orchestrate`` to keep each
module readable; ``orchestrate`` re-exports what its users import."""

from __future__ import annotations

import asyncio
import contextlib
import json
import random
import shutil
import signal
import socket
from collections.abc import Callable, Collection
from dataclasses import fields as dataclass_fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from aerobridge.config import AppConfig
from aerobridge.geometry import GeoPoint, geodetic_from_ned
from aerobridge.log import get_logger
from aerobridge.sim.camera_server import PoseSource
from aerobridge.sim.px4_params import ParamStore
from aerobridge.sim.scenario import InputsSpec, Scenario
from aerobridge.sim.vehicle import SimVehicle, SimVehicleParams
from aerobridge.sim.vehicle_sensors import GpsErrorParams
from aerobridge.sim.world import World
from aerobridge.vision.calibration import CameraCalibration, save_calibration

_log = get_logger("sim.orchestrate")

EBS_SYSID = 1
RECEIVER_SYSID = 2


class SimRunError(Exception):
    """The simulation could not be set up (ports, configs, processes)."""


# Ports handed out by this process: a port is named in a config long before its app binds it.
_HANDED_OUT: set[int] = set()
_PORT_RNG = random.Random()  # which free port is irrelevant to a run's results: not seeded
_EPHEMERAL_FALLBACK = (32768, 60999)  # Linux's default ip_local_port_range
# Above PX4 SITL's fixed ports (MAVLink 14540+, 14550, 14580+, 18570+, simulator 4560+).
_PICK_FROM = 20000


def _ephemeral_low() -> int:
    try:
        text = Path("/proc/sys/net/ipv4/ip_local_port_range").read_text(encoding="ascii")
        return int(text.split()[0])
    except (OSError, ValueError, IndexError):
        return _EPHEMERAL_FALLBACK[0]


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port that is free now and that nothing else will be given before its app binds it.

    The kernel's own choice (bind to port 0) is an ephemeral port, and the next socket anyone
    binds to port 0 (our link relay, MAVSDK, a parallel run) may get the same one before the app
    that was told it binds it: seen as "udp bind: Address already in use" in the fault suite at
    --jobs 2. So pick below the ephemeral range, where the kernel never hands out ports by itself,
    and never twice in this process."""
    low = _ephemeral_low()
    if low > _PICK_FROM + 1000:
        for _ in range(200):
            port = _PORT_RNG.randrange(_PICK_FROM, low)
            if port in _HANDED_OUT:
                continue
            with socket.socket(socket.AF_INET, kind) as s:
                try:
                    s.bind(("127.0.0.1", port))
                except OSError:
                    continue
            _HANDED_OUT.add(port)
            return port
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    _HANDED_OUT.add(port)
    return port


def popcount(mask: int) -> int:
    return bin(mask).count("1")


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
    receiver_key_file: Path | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The two companion computers' config documents (validated before they are written)."""
    fleet = [EBS_SYSID, RECEIVER_SYSID]

    def link(port: int, relay: int, name: str, key: Path = key_file) -> dict[str, Any]:
        return {
            "url": f"udp://127.0.0.1:{port}",
            "peer_address": f"127.0.0.1:{relay}",
            "key_file": str(key),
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
        "link": link(
            receiver_link_port, relay_for_receiver, "receiver", receiver_key_file or key_file
        ),
        "mission": {"system_id": RECEIVER_SYSID},
        "log": {"flight_log_dir": str(run_dir / "receiver")},
    }
    for doc in (ebs, receiver):
        AppConfig.model_validate(doc)
    return ebs, receiver


def with_scenario_mission(
    mission_doc: dict[str, Any], scenario_mission: dict[str, Any]
) -> dict[str, Any]:
    """The EBS app's ``mission:`` section: the scenario's settings (``ebs_mission``, already
    checked against the schema), under the world's own (its system id)."""
    return {**scenario_mission, **mission_doc}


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


# --- the world's vehicles ---------------------------------------------------------------------


def vehicle_params(**kwargs: Any) -> SimVehicleParams:
    """``SimVehicleParams`` with the fields this version has (``ideal`` comes with the vehicle's
    estimator errors; a vehicle without it has perfect telemetry anyway)."""
    known = {f.name for f in dataclass_fields(SimVehicleParams)}
    return SimVehicleParams(**{k: v for k, v in kwargs.items() if k in known})


def world_vehicles(
    scenario: Scenario,
    origin: GeoPoint,
    free_ports: bool,
    pick_port: Callable[[], int] = free_port,
) -> tuple[dict[str, SimVehicle], dict[str, int]]:
    gps = GpsErrorParams(
        sigma_horizontal_m=scenario.gps.sigma_horizontal_m,
        sigma_vertical_m=scenario.gps.sigma_vertical_m,
    )
    starts = {"ebs": scenario.vehicles.ebs, "receiver": scenario.receiver_start()}
    params_for = scenario.autopilot_params()
    known = set(ParamStore().names())
    for name, given in params_for.items():
        unknown = sorted(set(given) - known)
        if unknown:
            raise SimRunError(
                f"scenario {scenario.name!r}: the built-in autopilot has no parameter "
                f"{', '.join(unknown)} ({name}); it models {', '.join(sorted(known))}"
            )
    vehicles: dict[str, SimVehicle] = {}
    ports: dict[str, int] = {}
    for instance, (name, start) in enumerate(starts.items()):
        params = vehicle_params(
            gps=gps,
            gps_error=scenario.gps.sigma_horizontal_m > 0 or scenario.gps.sigma_vertical_m > 0,
            initial_yaw_deg=start.yaw_deg,
            px4_params=params_for[name],
            ideal=scenario.ideal,
        )
        home = geodetic_from_ned(np.array([start.north_m, start.east_m, 0.0]), origin)
        mavsdk_port = pick_port() if free_ports else 14540 + instance
        listen = pick_port() if free_ports else 14580 + instance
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


async def prefly_receiver(world: World, vehicle: SimVehicle, altitude_m: float) -> None:
    """The receiver is already on its mission, hovering, when it asks for a battery. Flown on the
    world's simulated time as fast as the host allows: no app is connected yet, and the vehicle's
    autopilot, dynamics, GPS error and battery all run on that time."""
    if not await world.fast_forward(lambda: vehicle.arming_inputs().home_set, max_sim_s=30.0):
        raise SimRunError("receiver: no GPS fix / home in time")
    vehicle.autopilot.arm(vehicle.sim_time_s(), True, False, vehicle.arming_inputs())
    vehicle.autopilot.takeoff(vehicle.sim_time_s())
    # The autopilot climbs on its estimate, so "there" is judged on what it reports: the truth
    # ends up off by the GPS height error's wander since home was set (1 m sigma; judged on the
    # truth, 5 seeds of the fault suite never "arrived").
    target = float(vehicle.reported_p_ned_m[2]) - altitude_m

    def hovering() -> bool:
        settled = abs(float(vehicle.truth.v_ned_m_s[2])) <= 0.2
        return abs(float(vehicle.reported_p_ned_m[2]) - target) <= 0.3 and settled

    if not await world.fast_forward(hovering, max_sim_s=60.0):
        raise SimRunError("receiver: did not reach its hover altitude in time")


async def prefly_receiver_realtime(
    world: World, vehicle: SimVehicle, altitude_m: float, timeout_s: float = 60.0
) -> None:
    """The same take-off with the world already running in real time (the old way: the bench's
    baseline)."""
    deadline = asyncio.get_running_loop().time() + timeout_s

    async def until(done: Callable[[], bool], what: str) -> None:
        while not done():
            if asyncio.get_running_loop().time() > deadline:
                raise SimRunError(f"receiver: {what} in time")
            await asyncio.sleep(0.05)

    await until(lambda: vehicle.arming_inputs().home_set, "no GPS fix / home")
    vehicle.autopilot.arm(vehicle.sim_time_s(), True, False, vehicle.arming_inputs())
    vehicle.autopilot.takeoff(vehicle.sim_time_s())
    target = float(vehicle.truth.p_ned_m[2]) - altitude_m
    await until(
        lambda: (
            abs(float(vehicle.truth.p_ned_m[2]) - target) <= 0.3
            and abs(float(vehicle.truth.v_ned_m_s[2])) <= 0.2
        ),
        "did not reach its hover altitude",
    )
    del world


# --- processes --------------------------------------------------------------------------------


async def stop_process(proc: asyncio.subprocess.Process, name: str) -> None:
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


async def stop_processes(
    procs: dict[str, asyncio.subprocess.Process],
    ended: Collection[str] = (),
    exit_wait_s: float = 10.0,
) -> None:
    """Both apps at once (each tidies up on its own, so there is no reason to wait in turn).
    An app whose mission has ended (``ended``) is on its way out: it gets ``exit_wait_s`` to exit
    by itself first, so its exit code is its own, not our signal's."""

    async def one(name: str, proc: asyncio.subprocess.Process) -> None:
        if name in ended and proc.returncode is None:
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(proc.wait(), timeout=exit_wait_s)
        await stop_process(proc, name)

    await asyncio.gather(*(one(n, p) for n, p in procs.items()))


def progress_line(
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


def clear_previous_run(run_dir: Path) -> None:
    """A reused ``--report DIR`` must not mix an earlier run's logs into this run's summary."""
    for sub in ("ebs", "receiver", "ulog", "px4-ebs", "px4-receiver"):
        shutil.rmtree(run_dir / sub, ignore_errors=True)
    for stale in (
        "world-truth.jsonl",
        "batteries.jsonl",
        "ebs.out",
        "receiver.out",
        "summary.json",
        "index.html",
        "ebs-sortie.json",  # the EBS's journal: a restart must not find the last run's job
    ):
        (run_dir / stale).unlink(missing_ok=True)


def spoil_inputs(inputs: InputsSpec, ebs_cfg: Path, ebs_doc: dict[str, Any]) -> None:
    """Replace the EBS app's good files by the bad ones the scenario names (``inputs``)."""
    if inputs.ebs_config == "corrupt":
        text = yaml.safe_dump(ebs_doc, sort_keys=False)
        ebs_cfg.write_bytes(text[: len(text) // 2].encode() + b"\n\xff\xfe\x00 [unclosed: {")
    elif inputs.ebs_config == "nonfinite":
        doc = {**ebs_doc, "mission": dict(ebs_doc.get("mission") or {})}
        safety = dict(doc["mission"].get("safety") or {})
        safety["keepout_radius_m"] = float("nan")
        doc["mission"]["safety"] = safety
        ebs_cfg.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    if inputs.ebs_calibration is None:
        return
    calib_path = ebs_cfg.parent / "ebs-calibration.yaml"
    if inputs.ebs_calibration == "wrong_camera":
        save_calibration(CameraCalibration.default(640, 480), calib_path)
    else:
        save_calibration(CameraCalibration.default(), calib_path)
        text = calib_path.read_text(encoding="utf-8")
        calib_path.write_text(text[: text.index("data:") + 12], encoding="utf-8")
    if inputs.ebs_config is None:  # (a config already spoilt is the first error anyway)
        doc = {**ebs_doc, "camera": {**(ebs_doc.get("camera") or {})}}
        doc["camera"]["calibration_file"] = str(calib_path)
        ebs_cfg.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")

"""``aerobridge sim``: the whole simulated handoff, the two companion apps as separate processes.

What it starts, in order:
1. the world: two ``SimVehicle``s on PX4 SITL's ports (EBS instance 0, receiver instance 1);
   or (``autopilot="px4"``) two PX4 SITL (SIH) instances started here, watched through their
   ground truth (``px4_world``); or nothing when ``external_vehicles`` names two MAVLink
   vehicles the user started; then the receiver's take-off to its hover altitude (the field
   drone's own mission: on the world's time for the built-in world, with pymavlink through the
   receiver's own URL on PX4 or external vehicles, ``px4_prefly``);
2. the EBS camera server (``sim://127.0.0.1:PORT``), posed from the world's truth (PX4's ground
   truth with ``autopilot="px4"``) or from the external vehicles' telemetry (a second MAVLink
   stream, by default PX4's GCS port 14550);
3. the two payload boards on ``socket://`` ports, joined so a dispensed battery lands on the
   receiver's slide; a UDP relay between the two link sockets (packet loss, link loss);
4. one config file per app, then ``aerobridge ebs run`` and ``aerobridge receiver request`` as
   child processes with those configs, exactly as on the two companion computers.

It shows live progress (phase, distance, lock error), applies the scenario's faults, ends when
the handoff is over (``until="clear"``: the EBS is on its way home and can no longer come near
the receiver, the receiver's mission has ended) or both missions have ended by themselves
(``until="landed"``), or on the timeout; stops what it started, and writes the flight logs, the
truth log and the report into the run directory. The world, not the apps, judges the run
(``aerobridge.sim.world_outcome``): batteries are counted on every run.

Over 400 lines because ``run_sim`` is one sequence of setup, supervision and teardown sharing
the run's state (kept in one function so its ``finally`` stops everything); its pieces live in
``orchestrate_parts``, the verdict in ``world_outcome``.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from aerobridge.config import AppConfig
from aerobridge.geometry import GeoPoint, geodetic_from_ned
from aerobridge.log import get_logger
from aerobridge.report.html import write_report, write_summary
from aerobridge.report.summary import ABORTED_EVENT, COMPLETED_EVENT, load_sources
from aerobridge.sim import dynamics as dyn
from aerobridge.sim import world_outcome as wo
from aerobridge.sim.app_processes import AppProcesses
from aerobridge.sim.camera_server import (
    MavlinkPoseSource,
    PoseSource,
    SimCameraServer,
    WorldPoseSource,
    geometry_from_config,
)
from aerobridge.sim.orchestrate_parts import (
    EBS_SYSID,
    RECEIVER_SYSID,
    LogTail,
    SimRunError,
    app_config_docs,
    clear_previous_run,
    free_port,
    popcount,
    prefly_receiver,
    prefly_receiver_realtime,
    progress_line,
    spoil_inputs,
    stop_process,
    stop_processes,
    with_scenario_mission,
    world_vehicles,
)
from aerobridge.sim.px4_prefly import PreflyError, take_off
from aerobridge.sim.px4_sitl import (
    PX4_SITL_ENV,
    Px4Install,
    Px4NotFound,
    Px4StartError,
    find_px4,
)
from aerobridge.sim.px4_world import Px4Pair, free_pair
from aerobridge.sim.scenario import Scenario, camera_error_spec, handoff_physics_params
from aerobridge.sim.vehicle import DEFAULT_HOME, SimVehicle
from aerobridge.sim.world import TruthLog, World, WorldParams
from aerobridge.sim.world_battery import BatteryHandoff, conservation, run_handoff_physics
from aerobridge.sim.world_faults import FaultBattery, FaultScheduler, FaultTargets
from aerobridge.sim.world_link_relay import LinkRelay

__all__ = [
    "EBS_SYSID",
    "RECEIVER_SYSID",
    "LogTail",
    "RunContext",
    "RunResult",
    "SimOptions",
    "SimRunError",
    "app_config_docs",
    "free_port",
    "run_sim",
]

_log = get_logger("sim.orchestrate")

EXIT_WAIT_S = 10.0  # until="landed": after both missions ended, time for the apps to exit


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
    # "clear": end once the handoff is over and the EBS cannot come near the receiver again;
    # "landed": wait for both missions to end by themselves (the EBS's whole return and landing).
    until: Literal["clear", "landed"] = "clear"
    html_report: bool = True  # campaigns write only summary.json per run
    # The receiver's take-off before the apps start, on simulated time as fast as the host
    # allows (False: in real time, as before; the bench's baseline).
    fast_prefly: bool = True
    # "builtin": the simulated vehicles; "px4": two PX4 SITL instances started here (found
    # through ``px4_install``, default ``$AEROBRIDGE_PX4_SITL``). Ignored with external_vehicles.
    autopilot: Literal["builtin", "px4"] = "builtin"
    px4_install: Px4Install | None = None
    px4_instances: tuple[int, int] | None = None  # (EBS, receiver); None: a free pair of 0-3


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


def _ebs_clear(world: World | None, ebs_home_ne: tuple[float, float]) -> bool:
    if world is None:
        return True  # external vehicles: no truth to judge by, the phases decide
    ebs, rec = world.vehicles["ebs"].truth, world.vehicles["receiver"].truth
    return wo.ebs_clear_of_receiver(
        (float(ebs.p_ned_m[0]), float(ebs.p_ned_m[1])),
        (float(rec.p_ned_m[0]), float(rec.p_ned_m[1])),
        ebs_home_ne,
        bool(ebs.in_air),
    )


async def run_sim(opts: SimOptions) -> RunResult:
    """Run one simulated handoff end to end; never leaves a process or socket behind."""
    t_wall0 = time.monotonic()
    timing: dict[str, float | None] = {}
    sc = opts.scenario
    # Absolute: the apps run with the run directory as their working directory.
    run_dir = opts.run_dir.resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    clear_previous_run(run_dir)
    say = opts.progress or (lambda _line: None)
    stop_world = asyncio.Event()
    tasks: list[asyncio.Task[Any]] = []
    procs: dict[str, asyncio.subprocess.Process] = {}
    apps: AppProcesses | None = None
    world: World | None = None
    camera: SimCameraServer | None = None
    camera_truth: dict[str, Any] = {}
    mav_source: MavlinkPoseSource | None = None
    relay: LinkRelay | None = None
    boards: dict[str, Any] = {}
    vehicles: dict[str, SimVehicle] = {}
    packs: dict[str, FaultBattery] = {}  # what the battery_drain fault drains
    battery_log: TruthLog | None = None
    physics: BatteryHandoff | None = None
    truth_path = run_dir / "world-truth.jsonl"
    exit_codes: dict[str, int | None] = {}
    batteries: dict[str, Any] | None = None
    app: str | None = None
    t_stop: float | None = None
    sim_at_apps0 = sim_at_end = 0.0
    pair: Px4Pair | None = None
    px4_info: dict[str, Any] | None = None
    try:
        # 1. the world or the external vehicles
        ports: dict[str, int] = {}
        receiver_start = sc.receiver_start()
        hover = sc.vehicles.receiver_hover_altitude_m
        receiver_geo = geodetic_from_ned(
            np.array([receiver_start.north_m, receiver_start.east_m, -hover]), opts.origin
        )
        ebs_home_ne = (sc.vehicles.ebs.north_m, sc.vehicles.ebs.east_m)
        pose_source: PoseSource
        if opts.external_vehicles is None and opts.autopilot == "px4":
            try:
                install = opts.px4_install or find_px4()
            except Px4NotFound as err:
                raise SimRunError(str(err)) from err
            try:
                instances = opts.px4_instances or free_pair()
                pair = Px4Pair(sc, opts.origin, run_dir, install, instances)
                say(
                    f"starting PX4 SITL ({install.describe()}): EBS instance {instances[0]}, "
                    f"receiver instance {instances[1]}"
                )
                await pair.start()
            except Px4StartError as err:
                raise SimRunError(f"PX4 did not start: {err}") from err
            # Wind stays calm: SIH has none (and the vehicles ignore the world's forces).
            truth_vehicles = pair.vehicles(opts.origin, time.monotonic)
            packs.update(truth_vehicles)
            world = World(
                truth_vehicles,
                dyn.WindParams(),
                sc.seed,
                WorldParams(),
                truth_log=truth_path,
            )
            pose_source = WorldPoseSource(world)
            ebs_url, receiver_url = pair.url("ebs"), pair.url("receiver")
        elif opts.external_vehicles is None:
            # Looked up at call time: tests replace ``orchestrate.free_port`` to take a port.
            vehicles, ports = world_vehicles(
                sc, opts.origin, opts.free_ports, pick_port=lambda: free_port()
            )
            wind = dyn.WindParams(
                steady_ned_m_s=sc.wind.steady_ned_m_s(),
                gust_sigma_m_s=sc.wind.gust_sigma_m_s,
                gust_sigma_vertical_m_s=0.3 * sc.wind.gust_sigma_m_s,
                gust_correlation_s=sc.wind.gust_correlation_s,
            )
            world = World(vehicles, wind, sc.seed, WorldParams(), truth_log=truth_path)
            for v in vehicles.values():
                await v.start()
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
        camera = SimCameraServer(
            pose_source, geometry, sc.camera, seed=sc.seed, errors=camera_error_spec(sc)
        )
        camera_truth = _camera_truth_json(camera)
        ports["camera"] = await camera.start()

        # 3. payload boards joined by the slide physics, and the link relay
        from aerobridge.sim.payload_board import SimPayloadBoard, link_boards

        for name in ("ebs", "receiver"):
            board = SimPayloadBoard(name, seed=sc.seed * 10 + len(boards))
            await board.start()
            ports[f"{name}_payload"] = await board.serve_tcp("127.0.0.1", 0)
            boards[name] = board
        if world is not None:
            on_battery = world.log_event
        else:
            battery_log = TruthLog(run_dir / "batteries.jsonl")
            on_battery = battery_log.write
        physics = BatteryHandoff(
            boards["ebs"],
            boards["receiver"],
            start_batteries=popcount(boards["ebs"].model.phys_mask),
            params=handoff_physics_params(sc),
            on_event=lambda ev, f: on_battery(ev, **f),
        )
        link_boards(boards["ebs"], boards["receiver"], physics=physics)
        if world is not None:
            world.handoff = physics
        elif mav_source is not None:
            tasks.append(
                asyncio.create_task(
                    run_handoff_physics(physics, mav_source.poses, stop_world), name="sim-battery"
                )
            )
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
        forged_key: Path | None = None
        if sc.link.receiver_key == "forged":
            forged_key = run_dir / "forged.key"
            if not forged_key.exists():
                write_key_file(forged_key, generate_key())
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
            forged_key,
        )
        for section, fields in camera_doc.items():
            ebs_doc.setdefault(section, {}).update(fields)
        ebs_doc["mission"] = with_scenario_mission(ebs_doc["mission"], sc.ebs_mission)
        AppConfig.model_validate(ebs_doc)
        ebs_cfg, rec_cfg = run_dir / "ebs.yaml", run_dir / "receiver.yaml"
        ebs_cfg.write_text(yaml.safe_dump(ebs_doc, sort_keys=False), encoding="utf-8")
        rec_cfg.write_text(yaml.safe_dump(rec_doc, sort_keys=False), encoding="utf-8")
        spoil_inputs(sc.inputs, ebs_cfg, ebs_doc)
        ctx = RunContext(run_dir, ebs_cfg, rec_cfg, receiver_geo, receiver_start.yaw_deg, ports)
        say(f"world up: ports {ports}")
        timing["setup_s"] = time.monotonic() - t_wall0

        real_autopilot = pair is not None or opts.external_vehicles is not None
        if real_autopilot and world is not None:
            # PX4's truth from now on: the receiver's take-off is in the truth log.
            tasks.append(asyncio.create_task(world.run(stop_world), name="sim-world"))
        # A real autopilot's take-off precedes the apps (no apps: nothing to take off for).
        if real_autopilot and opts.launch_apps:
            say("receiver taking off to its hover altitude (its autopilot, real time)")
            t_pre = time.monotonic()
            try:
                hovering = await take_off(
                    receiver_url,
                    hover,
                    receiver_start.yaw_deg if pair is not None else None,
                    timeout_s=120.0,
                )
            except (PreflyError, ValueError) as err:
                raise SimRunError(str(err)) from err
            timing["prefly_wall_s"] = time.monotonic() - t_pre
            say(
                f"receiver hovering at {hovering.rel_alt_m:.1f} m, heading "
                f"{hovering.yaw_deg:.0f} deg"
                + ("" if hovering.took_off else " (it was already in the air)")
            )
        elif not real_autopilot and world is not None:
            say("receiver taking off to its hover altitude (simulated time, fast)")
            t_pre = time.monotonic()
            if opts.fast_prefly:
                await prefly_receiver(world, vehicles["receiver"], hover)
                # From here on the apps watch: the world runs in real time.
                tasks.append(asyncio.create_task(world.run(stop_world), name="sim-world"))
            else:
                tasks.append(asyncio.create_task(world.run(stop_world), name="sim-world"))
                await prefly_receiver_realtime(world, vehicles["receiver"], hover)
            timing["prefly_wall_s"] = time.monotonic() - t_pre
            timing["prefly_sim_s"] = world.t_sim_s

        # 5. faults, apps, supervision
        t_run0 = time.monotonic()
        sim_at_apps0 = world.t_sim_s if world is not None else 0.0
        builder = opts.app_commands or default_app_commands
        ebs_cmd, rec_cmd = builder(ebs_cfg, rec_cfg, ctx)
        # The PX4 setting is the orchestrator's, not the apps' (their config loader takes
        # AEROBRIDGE_* as config overrides and warns about it).
        env = {
            **{k: v for k, v in os.environ.items() if not k.startswith(PX4_SITL_ENV)},
            "PYTHONUNBUFFERED": "1",
        }
        apps = AppProcesses({"ebs": ebs_cmd, "receiver": rec_cmd}, env, run_dir)
        procs = apps.procs
        scheduler = FaultScheduler(
            sc.faults,
            FaultTargets(
                apps=apps if opts.launch_apps else None,
                camera=camera.faults,
                relay=relay,
                world=world,
                vehicles=vehicles,
                batteries={**vehicles, **packs},
                boards=boards,
                base_packet_loss=sc.link.packet_loss,
            ),
            on_event=(lambda ev, f: world.log_event(ev, **f)) if world is not None else None,
        )
        tails = {"ebs": LogTail(run_dir / "ebs"), "receiver": LogTail(run_dir / "receiver")}
        if opts.launch_apps:
            for name in ("ebs", "receiver"):
                await apps.start(name)
        phases_now: dict[str, str] = {}  # for display (also the link's own phases)
        mission_phase: dict[str, str] = {}  # the missions' phases only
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
                        phases_now[name] = mission_phase[name] = phase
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
                say(progress_line(t_run, phases_now, world, pose_source))
            running = apps.running()
            if opts.launch_apps and not running and not apps.pending():
                break
            for name in procs:
                if apps.exited(name):  # a killed app to be restarted has not finished
                    finished.setdefault(name, now)
            if opts.launch_apps and opts.until == "clear":
                state = wo.EndState(
                    ebs_phase=mission_phase.get("ebs"),
                    ebs_finished="ebs" in finished,
                    receiver_finished="receiver" in finished,
                    ebs_clear=_ebs_clear(world, ebs_home_ne),
                    ebs_in_air=world is None or bool(world.vehicles["ebs"].truth.in_air),
                )
                if wo.handoff_over(state) and not scheduler.pending():
                    say("handoff over and the EBS clear of the receiver: stopping the apps")
                    break
            elif opts.launch_apps and "ebs" in finished and "receiver" in finished:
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
        timing["apps_s"] = time.monotonic() - t_run0
        sim_at_end = world.t_sim_s if world is not None else 0.0
        # What the apps log from now on is our stop, not theirs (an app whose mission has ended
        # is left to exit by itself).
        if any(p.returncode is None and n not in finished for n, p in procs.items()):
            t_stop = time.monotonic()
        t_before_stop = time.monotonic()
        await apps.settle()
        await stop_processes(procs, ended=set(finished), exit_wait_s=EXIT_WAIT_S)
        timing["stop_s"] = time.monotonic() - t_before_stop
        exit_codes = {name: proc.returncode for name, proc in procs.items()}
        if world is not None:
            world.log_event(
                "world.end",
                keepout_violations=world.keepout_violations,
                min_separation_m=world.min_separation_m,
                vehicles=world.vehicle_states(),
                slides_x={n: round(float(b.model.slide_x), 3) for n, b in boards.items()},
            )
        logs = [*tails["ebs"].files(), *tails["receiver"].files()]
        app = wo.app_outcome(wo.before(load_sources(logs), t_stop), exit_codes, timed_out)
    finally:
        t_teardown = time.monotonic()
        stop_world.set()
        for proc in procs.values():
            if proc.returncode is None:
                await stop_process(proc, "child")
        if pair is not None:
            px4_codes = await pair.stop()
            px4_info = {
                "instances": {n: p.instance for n, p in pair.px4.items()},
                "exit_codes": px4_codes,
                "ulogs": pair.keep_ulogs(run_dir),
            }
            px4_info["estimator"] = _ulog_figures(run_dir, px4_info["ulogs"])
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.wait_for(task, timeout=2.0)
        if physics is not None and boards:
            rec_model = boards["receiver"].model
            batteries = conservation(
                physics.ledger,
                popcount(boards["ebs"].model.phys_mask),
                popcount(rec_model.phys_mask),
                rec_model.batteries_lost,
            )
            batteries["receiver_ir"] = bool(rec_model.ir_mask & 1)
            if not batteries["conserved"]:
                _log.error("sim.batteries.not_conserved", **batteries)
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
        if battery_log is not None:
            battery_log.close()
        timing["teardown_s"] = time.monotonic() - t_teardown

    outcome = wo.reconcile(app, batteries)
    logs = [
        *sorted((run_dir / "ebs").glob("*.jsonl")),
        *sorted((run_dir / "receiver").glob("*.jsonl")),
    ]
    for extra_log in (truth_path, run_dir / "batteries.jsonl"):
        if extra_log.exists():
            logs.append(extra_log)
    wall_apps = timing.get("apps_s")
    sim_speed: dict[str, Any] = {
        k: (round(v, 3) if v is not None else None) for k, v in timing.items()
    }
    if world is not None and wall_apps:
        # Simulated seconds per wall second while the apps ran: 1.0 unless the host is too busy
        # for the world's 100 Hz (then the apps see a slow world).
        sim_speed["sim_per_wall_apps"] = round((sim_at_end - sim_at_apps0) / wall_apps, 3)
        sim_speed["sim_s"] = round(world.t_sim_s, 2)
    extra: dict[str, Any] = {
        "outcome": outcome,
        "app_outcome": app,
        "expected_outcome": sc.expect.outcome,
        "as_expected": sc.expect.accepts(outcome),
        "expect_takeoff": sc.expect.ebs_takes_off,
        "expect_refusal": sc.expect.ebs_refuses_start,
        "scenario": sc.name,
        "seed": sc.seed,
        "ideal": sc.ideal,
        "camera_errors": camera_truth,
        "batteries": batteries,
        "exit_codes": exit_codes,
        # The apps killed (``app_kill``) and started, by name: a restart is a second start.
        "processes": {"kills": dict(apps.kills), "starts": dict(apps.starts)}
        if apps is not None
        else None,
        "link_relay": {
            "forwarded": relay.stats.forwarded,
            "dropped": relay.stats.dropped,
            # The attack datagrams injected (``link_attack``), by the app attacked and kind.
            "injected": {
                ("ebs" if side == "a" else "receiver"): dict(kinds)
                for side, kinds in sorted(relay.stats.injected.items())
            },
        }
        if relay is not None
        else None,
        "sim_speed": sim_speed,
        "autopilot": "external"
        if opts.external_vehicles is not None
        else ("px4" if pair is not None else "builtin"),
    }
    if px4_info is not None:
        extra["px4"] = px4_info
    if world is not None:
        extra["keepout_violations"] = world.keepout_violations
        extra["min_separation_m"] = world.min_separation_m
    t_report = time.monotonic()
    if opts.html_report:
        report: Path | None
        images = [
            (f"{name}'s PX4: estimate vs SIH truth, setpoints vs response", png)
            for name in ("ebs", "receiver")
            if (png := run_dir / "ulog" / f"{name}.png").is_file()
        ]
        report, data = write_report(logs, run_dir, extra, images)
    else:
        report, data = None, write_summary(logs, run_dir, extra)
    data["sim_speed"]["report_s"] = round(time.monotonic() - t_report, 3)
    data["wall_s"] = round(time.monotonic() - t_wall0, 2)
    (run_dir / "summary.json").write_text(_dumps(data), encoding="utf-8")
    return RunResult(data, report, 0 if outcome == "delivered" else 1)


def _ulog_figures(run_dir: Path, ulogs: dict[str, list[str]]) -> dict[str, Any]:
    """Per vehicle, its last ULog's estimator errors against SIH's truth and its velocity
    tracking, plus a plot (``ulog/<name>.png``); a log pyulog cannot read is named, not fatal."""
    from aerobridge.report.ulog import UlogError, ulog_figure, ulog_figures

    out: dict[str, Any] = {}
    for name, files in ulogs.items():
        if not files:
            continue
        path = run_dir / files[-1]
        try:
            out[name] = ulog_figures(path)
            ulog_figure(path, run_dir / "ulog" / f"{name}.png", f"{name}: PX4 vs SIH truth")
        except UlogError as err:
            out[name] = {"file": path.name, "error": str(err)}
    return out


def _dumps(data: dict[str, Any]) -> str:
    import json

    return json.dumps(data, indent=2) + "\n"


def _camera_truth_json(camera: SimCameraServer) -> dict[str, Any]:
    """The run's true camera against the calibration the app loads (what the errors drew)."""
    t = camera.truth
    K = t.calib.K
    return {
        "ideal": t.ideal,
        "mount_error_deg": [round(float(a), 3) for a in t.mount_error_deg],
        "true_fx_fy_cx_cy": [round(float(x), 2) for x in (K[0, 0], K[1, 1], K[0, 2], K[1, 2])],
        "true_dist": [round(float(x), 5) for x in t.calib.dist.ravel()],
        "latency_s": t.latency_s,
        "jitter_s": t.jitter_s,
        "rolling_shutter_s": t.rolling_shutter_s,
    }

"""`aerobridge sim` (the full simulated handoff), `sim experiment approaches`,
`sim scenario-schema`, and the top-level `aerobridge report`."""

from __future__ import annotations

import asyncio
import json
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from aerobridge.cli.apps import app, sim_app
from aerobridge.cli.common import fail, finite

experiment_app = typer.Typer(help="The paper's downwash experiments on the simulated dynamics.")
sim_app.add_typer(experiment_app, name="experiment")

_EXTERNAL_HELP = (
    "Fly two external MAVLink vehicles (e.g. PX4 SITL instances 0 and 1) instead of the built-in "
    "world: EBS_URL RECEIVER_URL are the apps' MAVSDK connection strings, e.g. "
    "udpin://0.0.0.0:14540 udpin://0.0.0.0:14541"
)


@sim_app.callback(invoke_without_command=True)
def sim(
    ctx: typer.Context,
    seed: int | None = typer.Option(
        None, "--seed", min=0, max=2**32 - 1, help="Override the scenario's seed"
    ),
    wind_mps: float | None = typer.Option(
        None, "--wind-mps", min=0.0, max=20.0, callback=finite, help="Steady wind, m/s"
    ),
    gust_mps: float | None = typer.Option(
        None, "--gust-mps", min=0.0, max=10.0, callback=finite, help="Gust sigma, m/s"
    ),
    receiver_distance_m: float | None = typer.Option(
        None,
        "--receiver-distance-m",
        min=1.0,
        max=2000.0,
        callback=finite,
        help="Receiver this far north of the EBS start",
    ),
    scenario: Annotated[
        Path | None, typer.Option("--scenario", help="Scenario YAML (scenarios/)")
    ] = None,
    external_vehicles: tuple[str, str] | None = typer.Option(
        None, "--external-vehicles", help=_EXTERNAL_HELP
    ),
    camera_mavlink: str = typer.Option(
        "udpin:0.0.0.0:14550",
        "--camera-mavlink",
        help="With --external-vehicles: the pymavlink URL the camera reads both poses from",
    ),
    report: Annotated[
        Path, typer.Option("--report", help="Run directory: configs, flight logs, the report")
    ] = Path("runs/sim"),
    calibration: Annotated[
        Path | None,
        typer.Option("--calibration", help="EBS camera calibration file (both camera and app)"),
    ] = None,
    board: Annotated[
        Path | None, typer.Option("--board", help="Receiver board YAML (both camera and app)")
    ] = None,
    timeout_s: float | None = typer.Option(
        None, "--timeout-s", min=1.0, max=86400.0, callback=finite, help="Wall-clock limit"
    ),
    free_ports: bool = typer.Option(
        True,
        "--free-ports/--px4-ports",
        help="The built-in world's vehicles on free UDP ports (default: a PX4 SITL or another "
        "simulation may be running), or on PX4 SITL's own (MAVSDK 14540+i, vehicle 14580+i)",
    ),
    as_json: bool = typer.Option(False, "--json", help="Last stdout line: the JSON summary"),
    ideal: bool = typer.Option(
        False, "--ideal", help="Perfect sensors (no estimator/camera errors) for comparison"
    ),
    until_landed: bool = typer.Option(
        False,
        "--until-landed",
        help="Wait for the EBS to fly home and land (default: end once the handoff is over and "
        "the EBS is clear of the receiver)",
    ),
    no_html: bool = typer.Option(False, "--no-html", help="Write summary.json only, no report"),
    autopilot: str = typer.Option(
        "builtin",
        "--autopilot",
        help="builtin: the simulated vehicles; px4: two PX4 SITL (SIH) instances started here "
        "(0: EBS, 1: receiver), found through AEROBRIDGE_PX4_SITL (docs/sitl.md)",
    ),
) -> None:
    """Run the full two-drone handoff in simulation; exit code 0 when the world saw a battery
    delivered (it arrived on the receiver's slide and the receiver's IR confirmed it)."""
    if ctx.invoked_subcommand is not None:
        return
    from aerobridge.log import configure_logging
    from aerobridge.sim.orchestrate import SimOptions, SimRunError, run_sim
    from aerobridge.sim.scenario import Scenario, ScenarioError, load_scenario, with_overrides

    if autopilot not in ("builtin", "px4"):
        fail(f"--autopilot {autopilot!r}: choose builtin or px4")
    if autopilot == "px4" and external_vehicles is not None:
        fail("--autopilot px4 starts its own PX4: drop --external-vehicles (or the other way)")
    try:
        sc = load_scenario(scenario) if scenario is not None else Scenario()
    except ScenarioError as err:
        fail(str(err))
    on_px4 = autopilot == "px4" or external_vehicles is not None
    px4_install = None
    if on_px4:
        from aerobridge.sim.px4_world import px4_incompatible

        why = px4_incompatible(sc, wind_mps, gust_mps, ideal)
        if why is not None:
            where = "--autopilot px4" if autopilot == "px4" else "--external-vehicles"
            fail(f"{where}: {why}")
    if autopilot == "px4":
        from aerobridge.sim.px4_sitl import Px4NotFound, find_px4

        try:
            px4_install = find_px4()
        except Px4NotFound as err:
            fail(str(err))
    try:
        sc = with_overrides(
            sc, seed, wind_mps, gust_mps, receiver_distance_m, ideal=True if ideal else None
        )
    except ScenarioError as err:
        fail(str(err))
    except ValueError as err:
        fail(f"bad option: {err}")
    if timeout_s is not None:
        sc = sc.model_copy(update={"timeout_s": timeout_s})
    report.mkdir(parents=True, exist_ok=True)
    configure_logging("warning", report / f"sim-{time.strftime('%Y%m%d-%H%M%S')}.jsonl")
    opts = SimOptions(
        scenario=sc,
        run_dir=report,
        external_vehicles=external_vehicles,
        camera_mavlink_url=camera_mavlink,
        free_ports=free_ports,
        calibration_file=calibration,
        board_file=board,
        progress=lambda line: typer.echo(line, err=True),
        until="landed" if until_landed else "clear",
        html_report=not no_html,
        autopilot="px4" if autopilot == "px4" else "builtin",
        px4_install=px4_install,
    )
    for path in (calibration, board):
        if path is not None and not path.is_file():
            fail(f"{path}: no such file")
    from aerobridge.sim.vehicle_errors import SimVehicleIoError

    try:
        result = asyncio.run(run_sim(opts))
    except SimVehicleIoError as err:
        todo = (
            "another program took the free port just picked: run again"
            if free_ports
            else "stop what uses it (PX4 SITL or another simulation?), or run without "
            "--px4-ports to use free ports"
        )
        fail(f"{err}; {todo}")
    except SimRunError as err:
        fail(str(err), code=1)
    except OSError as err:
        fail(f"cannot set up the simulation: {err}", code=1)
    s = result.summary
    typer.echo(
        f"outcome: {s['outcome']}  report: {result.report}  wall: {s.get('wall_s')} s", err=True
    )
    if as_json:
        typer.echo(json.dumps(s, separators=(",", ":")))
    raise typer.Exit(result.exit_code)


@sim_app.command("campaign")
def campaign(
    runs: int = typer.Option(10, "--runs", min=1, max=10000, help="Number of handoffs"),
    jobs: int = typer.Option(1, "--jobs", min=1, max=64, help="Runs at a time (local)"),
    scenario: Annotated[
        Path | None, typer.Option("--scenario", help="Base scenario YAML (scenarios/)")
    ] = None,
    wind_mps: float | None = typer.Option(None, "--wind-mps", min=0.0, max=20.0),
    gust_mps: float | None = typer.Option(None, "--gust-mps", min=0.0, max=10.0),
    seed: int = typer.Option(0, "--seed", min=0, help="The campaign's seed (each run's derives)"),
    ideal: bool = typer.Option(False, "--ideal", help="Perfect sensors, for comparison"),
    out: Annotated[
        Path, typer.Option("--out", help="Campaign directory: runs, campaign.json, index.html")
    ] = Path("runs/campaign"),
    cluster: str | None = typer.Option(
        None,
        "--cluster",
        help="Dask scheduler address (tcp://host:8786) to run on; needs aerobridge[cluster]",
    ),
    as_json: bool = typer.Option(False, "--json", help="Last stdout line: the campaign JSON"),
) -> None:
    """Run N simulated handoffs with random start geometry (receiver 10-40 m away, any
    heading, seeded per run) and print the success rate and the distributions."""
    from aerobridge.report import campaign as rc
    from aerobridge.sim import campaign as cp
    from aerobridge.sim.scenario import Scenario, ScenarioError, load_scenario, with_overrides

    try:
        base = load_scenario(scenario) if scenario is not None else Scenario()
        base = with_overrides(base, None, wind_mps, gust_mps, ideal=True if ideal else None)
    except ScenarioError as err:
        fail(str(err))
    except ValueError as err:
        fail(f"bad option: {err}")
    out.mkdir(parents=True, exist_ok=True)
    specs = cp.plan(base, runs, seed, out.resolve())
    where = f"Dask scheduler {cluster}" if cluster else f"{jobs} local job(s)"
    typer.echo(f"campaign: {runs} runs of {base.name!r} on {where} -> {out}", err=True)
    t0 = time.monotonic()
    try:
        results = cp.run_cluster(specs, cluster) if cluster else cp.run_local(specs, jobs)
    except cp.CampaignError as err:
        fail(str(err), code=1)
    meta = {
        "scenario": base.name,
        "runs": runs,
        "jobs": jobs,
        "cluster": cluster,
        "seed": seed,
        "wind_m_s": base.wind.speed_m_s,
        "gust_sigma_m_s": base.wind.gust_sigma_m_s,
        "ideal": base.ideal,
        "wall_s": round(time.monotonic() - t0, 1),
    }
    rc.write_json(out / "campaign.json", meta, results)
    rc.write_html(out / "index.html", meta, results)
    title = (
        f"campaign {base.name}: {runs} runs, wind {base.wind.speed_m_s} m/s, gusts "
        f"{base.wind.gust_sigma_m_s} m/s, seed {seed}, {'ideal' if base.ideal else 'realistic'}"
        f" sensors, {meta['wall_s']} s"
    )
    typer.echo(rc.table(rc.aggregate(results), title))
    typer.echo(rc.runs_table(results), err=True)
    typer.echo(f"results: {out / 'campaign.json'}  page: {out / 'index.html'}", err=True)
    if as_json:
        typer.echo(
            json.dumps(
                {"campaign": meta, "aggregate": rc.aggregate(results)}, separators=(",", ":")
            )
        )


@sim_app.command("suite")
def suite(
    folder: Annotated[
        Path, typer.Option("--scenarios", help="Folder of scenario YAML files")
    ] = Path("scenarios"),
    name_filter: str | None = typer.Option(
        None, "--filter", help="Only scenarios whose name (or file stem) has this, or a glob"
    ),
    tag: str | None = typer.Option(None, "--tag", help="Only scenarios with this tag, e.g. ci"),
    autopilot: str = typer.Option(
        "builtin", "--autopilot", help="builtin, or px4 (PX4 SITL through AEROBRIDGE_PX4_SITL)"
    ),
    jobs: int = typer.Option(1, "--jobs", min=1, max=64, help="Scenarios at a time"),
    out: Annotated[
        Path, typer.Option("--out", help="Suite directory: one run folder per scenario")
    ] = Path("runs/suite"),
    as_json: bool = typer.Option(False, "--json", help="Last stdout line: the suite JSON"),
) -> None:
    """Run every scenario, judge each by its expected outcome and by the invariants (keep-out,
    separation, altitude floor, gated dispense, a safe end, batteries conserved, errors
    handled) read from the world's ground truth; exit 0 only when every scenario passed."""
    from aerobridge.report import suite as rs
    from aerobridge.sim import suite as su

    if autopilot not in ("builtin", "px4"):
        fail(f"--autopilot {autopilot!r}: choose builtin or px4")
    if not folder.is_dir():
        fail(f"{folder}: no such folder")
    if autopilot == "px4":
        from aerobridge.sim.px4_sitl import Px4NotFound, find_px4

        try:
            find_px4()
        except Px4NotFound as err:
            fail(str(err))
    try:
        cases = su.discover(folder, name_filter, tag)
    except su.SuiteError as err:
        fail(str(err))
    if not cases:
        fail(f"{folder}: no scenario matches (filter {name_filter!r}, tag {tag!r})")
    out.mkdir(parents=True, exist_ok=True)
    typer.echo(
        f"suite: {len(cases)} scenario(s) on {autopilot}, {jobs} at a time -> {out}", err=True
    )
    t0 = time.monotonic()
    results = [r.as_dict() for r in su.run_suite(cases, out.resolve(), jobs, autopilot)]
    meta = {
        "folder": str(folder),
        "filter": name_filter,
        "tag": tag,
        "autopilot": autopilot,
        "jobs": jobs,
        "wall_s": round(time.monotonic() - t0, 1),
    }
    rs.write_json(out / "suite.json", meta, results)
    rs.write_html(out / "index.html", meta, results)
    typer.echo(
        rs.table(results, f"suite on {autopilot}: {len(cases)} scenarios, {meta['wall_s']} s")
    )
    why = rs.failures(results)
    if why:
        typer.echo(why, err=True)
    typer.echo(f"results: {out / 'suite.json'}  page: {out / 'index.html'}", err=True)
    if as_json:
        typer.echo(json.dumps({"suite": meta, "totals": rs.totals(results)}, separators=(",", ":")))
    ran = [r for r in results if not r["skipped"]]
    raise typer.Exit(0 if ran and all(r["passed"] for r in ran) else 1)


@sim_app.command("scenario-schema")
def scenario_schema() -> None:
    """Print the scenario document's JSON schema."""
    from aerobridge.sim.scenario import scenario_json_schema

    typer.echo(json.dumps(scenario_json_schema(), indent=2))


@experiment_app.command("approaches")
def approaches(
    iterations: int = typer.Option(
        50, "--iterations", "-n", min=1, max=10_000, help="Per trajectory"
    ),
    seed: int = typer.Option(0, "--seed", min=0, max=2**32 - 1),
    out: Annotated[
        Path | None, typer.Option("--out", help="Write plots and results.json here")
    ] = None,
    quick: bool = typer.Option(False, "--quick", help="3 iterations, no height sweep (tests)"),
    as_json: bool = typer.Option(False, "--json", help="Last stdout line: the results as JSON"),
) -> None:
    """Fly H-V, H-H, V-V and V-H and report the receiver's displacement (paper, Figure 14b),
    plus the downwash model's thrust-change sweep (Figure 6b)."""
    from aerobridge.sim.experiment import (
        ranking,
        reproduces_paper,
        run_approaches,
        run_heights,
        thrust_sweep,
    )

    n = 3 if quick else iterations
    stats = run_approaches(n, seed)
    typer.echo(
        f"{'trajectory':<11}{'mean [m]':>10}{'std [m]':>10}{'max [m]':>10}{'max overlap':>13}"
    )
    for s in stats:
        typer.echo(
            f"{s.approach:<11}{s.mean_m:>10.3f}{s.std_m:>10.3f}{s.max_m:>10.3f}{s.max_overlap:>13.0%}"
        )
    order = ranking(stats)
    ok = reproduces_paper(stats)
    typer.echo(f"ranking (highest first): {' > '.join(order)}; paper's ranking reproduced: {ok}")
    separations = (0.15, 0.30, 0.45, 0.60)
    sweep = thrust_sweep(separations)
    typer.echo("thrust change [gF] of the lower propeller (model), by alt between propellers:")
    typer.echo(f"{'overlap':<9}" + "".join(f"{100 * a:>8.0f}cm" for a in separations))
    for overlap, loss in sweep.items():
        typer.echo(f"{overlap:<9.0%}" + "".join(f"{v:>10.0f}" for v in loss))
    heights = [] if quick else run_heights(seed=seed)
    if heights:
        typer.echo(
            "EBS right above, receiver mean displacement: "
            + ", ".join(f"{h:.1f} m: {d:.3f} m" for h, d in heights)
        )
    results = {
        "iterations": n,
        "seed": seed,
        "approaches": {
            s.approach: {
                "mean_m": s.mean_m,
                "std_m": s.std_m,
                "max_m": s.max_m,
                "max_overlap": s.max_overlap,
                "displacements_m": s.displacements_m,
            }
            for s in stats
        },
        "ranking": order,
        "reproduces_paper": ok,
        "thrust_change_gf": {f"{k:.2f}": v for k, v in sweep.items()},
        "separations_m": list(separations),
        "heights": [{"separation_m": h, "mean_displacement_m": d} for h, d in heights],
    }
    if out is not None:
        from aerobridge.report.experiment_figures import (
            approaches_figure,
            heights_figure,
            thrust_sweep_figure,
        )

        out.mkdir(parents=True, exist_ok=True)
        approaches_figure(stats, out / "approaches.png")
        thrust_sweep_figure(separations, sweep, out / "thrust_sweep.png")
        if heights:
            heights_figure(heights, out / "heights.png")
        (out / "results.json").write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
        typer.echo(f"plots and results in {out}", err=True)
    if as_json:
        typer.echo(json.dumps(results, separators=(",", ":")))


@app.command("report")
def report_cmd(
    logs: Annotated[
        list[Path],
        typer.Argument(help="JSON-lines flight logs (and a sim truth log), PX4 ULogs (.ulg)"),
    ],
    out: Annotated[Path, typer.Option("--out", help="Output directory")] = Path("runs/report"),
) -> None:
    """Write an HTML report (index.html) and summary.json from flight logs, real or simulated.
    PX4 ULogs (``.ulg``, e.g. a sim run's ``ulog/``) get their own figures: PX4's estimate
    against SIH's ground truth, setpoints against PX4's response (``ulog.json``, one PNG each)."""
    from aerobridge.report.html import write_report

    missing = [p for p in logs if not p.is_file()]
    if missing:
        fail(f"{missing[0]}: no such flight log")
    ulogs = [p for p in logs if p.suffix == ".ulg"]
    images: list[tuple[str, Path]] = []
    logs = [p for p in logs if p.suffix != ".ulg"]
    out.mkdir(parents=True, exist_ok=True)
    if ulogs:
        from aerobridge.report.ulog import UlogError, ulog_figure, ulog_figures

        figures = {}
        for path in ulogs:
            try:
                figures[path.name] = ulog_figures(path)
                png = ulog_figure(path, out / f"{path.stem}.png", path.name)
            except UlogError as err:
                fail(str(err))
            images.append((f"{path.name}: PX4's estimate vs SIH truth, setpoints vs response", png))
            typer.echo(str(png))
        (out / "ulog.json").write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
        if not logs:
            typer.echo(str(out / "ulog.json"))
            return
    index, _ = write_report(logs, out, images=images)
    typer.echo(str(index))
    sys.stdout.flush()

"""``aerobridge sim campaign``: many simulated handoffs with random start geometry, in parallel.

Each run is a whole ``aerobridge sim --json`` in its own process (its own world, apps and
ports), with the base scenario and the run's own start geometry and seed: the receiver 10-40 m
from the EBS in any direction, both headed anywhere, drawn from ``SeedSequence([seed, i])``.
Runs go to a local pool of ``jobs`` workers or, with ``cluster``, to a Dask distributed
scheduler (the optional extra ``aerobridge[cluster]``); the function run is the same either way,
so are the results for the same seeds. ``aerobridge.report.campaign`` aggregates them.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from aerobridge.log import get_logger
from aerobridge.sim.scenario import Scenario, StartPose, parse_scenario

_log = get_logger("sim.campaign")

RECEIVER_DISTANCE_M = (10.0, 40.0)
# A run that has not ended by itself in this long beyond its scenario's timeout is killed.
RUN_KILL_MARGIN_S = 60.0


class CampaignError(Exception):
    """A campaign that cannot run (bad options, no cluster)."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: its index, its scenario document, where it writes."""

    index: int
    scenario: dict[str, Any]
    run_dir: str
    geometry: dict[str, float]
    # More ``aerobridge sim`` options for this run (the suite's ``--autopilot px4``).
    args: tuple[str, ...] = ()


def run_geometry(seed: int, index: int) -> dict[str, float]:
    """The run's start geometry: receiver distance and bearing from the EBS, both headings."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    lo, hi = RECEIVER_DISTANCE_M
    return {
        "distance_m": float(rng.uniform(lo, hi)),
        "bearing_deg": float(rng.uniform(0.0, 360.0)),
        "receiver_yaw_deg": float(rng.uniform(-180.0, 180.0)),
        "ebs_yaw_deg": float(rng.uniform(-180.0, 180.0)),
        "seed": int(np.random.SeedSequence([seed, index, 1]).generate_state(1)[0] % 2**31),
    }


def run_scenario(base: Scenario, geometry: dict[str, float]) -> Scenario:
    """The base scenario with the run's geometry and seed (faults, wind, sensors unchanged)."""
    b = math.radians(geometry["bearing_deg"])
    d = geometry["distance_m"]
    ebs = base.vehicles.ebs
    receiver = StartPose(
        north_m=ebs.north_m + d * math.cos(b),
        east_m=ebs.east_m + d * math.sin(b),
        yaw_deg=round(geometry["receiver_yaw_deg"], 6),
    )
    vehicles = base.vehicles.model_copy(
        update={
            "ebs": ebs.model_copy(update={"yaw_deg": round(geometry["ebs_yaw_deg"], 6)}),
            "receiver": receiver,
        }
    )
    doc = base.model_dump(mode="json")
    doc.update(
        seed=int(geometry["seed"]),
        receiver_distance_m=None,
        vehicles=vehicles.model_dump(mode="json"),
    )
    return parse_scenario(doc, f"{base.name} (campaign run)")


def plan(base: Scenario, runs: int, seed: int, out_dir: Path) -> list[RunSpec]:
    specs = []
    for i in range(runs):
        geom = run_geometry(seed, i)
        sc = run_scenario(base, geom)
        specs.append(RunSpec(i, sc.model_dump(mode="json"), str(out_dir / f"run-{i:03d}"), geom))
    return specs


def run_one(spec: RunSpec) -> dict[str, Any]:
    """One run as ``aerobridge sim --json`` in a child process; returns its summary (or the
    failure, as a summary whose outcome says so). Top-level, picklable: Dask workers call it."""
    run_dir = Path(spec.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    scenario_file = run_dir / "scenario.yaml"
    scenario_file.write_text(yaml.safe_dump(spec.scenario, sort_keys=False), encoding="utf-8")
    cmd = [
        sys.executable,
        "-m",
        "aerobridge",
        "sim",
        "--scenario",
        str(scenario_file),
        "--free-ports",
        "--json",
        "--no-html",
        "--report",
        str(run_dir),
        *spec.args,
    ]
    timeout = float(spec.scenario.get("timeout_s", 300.0)) + RUN_KILL_MARGIN_S
    t0 = time.monotonic()
    summary: dict[str, Any]
    try:
        with (run_dir / "sim.out").open("wb") as err:
            proc = subprocess.run(
                cmd, stdout=subprocess.PIPE, stderr=err, timeout=timeout, check=False
            )
        lines = proc.stdout.decode("utf-8", "replace").strip().splitlines()
        summary = json.loads(lines[-1]) if lines else {}
        if not isinstance(summary, dict) or "outcome" not in summary:
            summary = {"outcome": "sim_error", "exit_code": proc.returncode}
    except subprocess.TimeoutExpired:
        summary = {"outcome": "sim_killed"}
    except (json.JSONDecodeError, OSError) as err:
        summary = {"outcome": "sim_error", "error": str(err)}
    summary.setdefault("wall_s", round(time.monotonic() - t0, 2))
    summary["run"] = spec.index
    summary["geometry"] = spec.geometry
    return summary


Runner = Callable[[RunSpec], dict[str, Any]]


def run_local(
    specs: Iterable[RunSpec], jobs: int, runner: Runner | None = None
) -> list[dict[str, Any]]:
    """``jobs`` runs at a time; each run is its own process tree, so threads are enough here."""
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(runner or run_one, specs))


def run_cluster(
    specs: list[RunSpec],
    address: str,
    runner: Runner | None = None,
    connect_timeout_s: float = 30.0,
) -> list[dict[str, Any]]:
    """Send the runs to a Dask distributed scheduler at ``address`` (``aerobridge[cluster]``)."""
    try:
        from distributed import Client
    except ImportError as err:
        raise CampaignError(
            "--cluster needs the optional extra: pip install 'aerobridge[cluster]'"
        ) from err
    try:
        client = Client(address, timeout=connect_timeout_s)
    except (OSError, TimeoutError, ValueError) as err:
        raise CampaignError(f"cannot reach the Dask scheduler at {address}: {err}") from err
    try:
        # pure=False: two runs with equal specs are still two runs.
        futures = client.map(runner or run_one, specs, pure=False)
        results: list[dict[str, Any]] = client.gather(futures)
        return results
    finally:
        client.close()

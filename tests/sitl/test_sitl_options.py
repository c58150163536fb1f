"""``aerobridge sim --autopilot px4`` and ``--external-vehicles``: what cannot apply on PX4 is an
error (one line, exit 2), never silently ignored; a missing PX4 setting says so. Fast: every
check happens before anything starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from aerobridge.sim.px4_sitl import PX4_SITL_ENV
from aerobridge.sim.px4_world import px4_incompatible
from aerobridge.sim.scenario import Scenario, parse_scenario
from tests.badinput.conftest import assert_one_line_error, run_cli

PX4 = ["--autopilot", "px4"]
EXTERNAL = ["--external-vehicles", "udpin://0.0.0.0:14540", "udpin://0.0.0.0:14541"]


@pytest.fixture
def px4_env(tmp_path: Path) -> dict[str, str]:
    """A PX4 setting that resolves (a run script never started: the checks come first)."""
    script = tmp_path / "run-px4"
    script.write_text("#!/bin/sh\nexit 1\n")
    script.chmod(0o755)
    return {PX4_SITL_ENV: str(script)}


@pytest.mark.parametrize("where", [PX4, EXTERNAL], ids=["px4", "external"])
@pytest.mark.parametrize(
    ("option", "needle"),
    [
        (["--wind-mps", "3"], "no wind"),
        (["--gust-mps", "1"], "no wind"),
        (["--ideal"], "--ideal"),
    ],
    ids=["wind", "gust", "ideal"],
)
def test_options_that_cannot_apply_on_px4_are_errors(
    where: list[str], option: list[str], needle: str, px4_env: dict[str, str], tmp_path: Path
) -> None:
    out = run_cli(["sim", *where, *option, "--report", str(tmp_path / "r")], env=px4_env)
    assert_one_line_error(out, needle, where[0])
    assert not (tmp_path / "r").exists()  # refused before anything was set up


def test_a_windy_scenario_is_refused_on_px4(px4_env: dict[str, str], tmp_path: Path) -> None:
    sc = tmp_path / "windy.yaml"
    sc.write_text("name: windy\nwind: {speed_m_s: 4.0}\n")
    out = run_cli(
        ["sim", *PX4, "--scenario", str(sc), "--report", str(tmp_path / "r")], env=px4_env
    )
    assert_one_line_error(out, "'windy' has wind")


def test_missing_px4_setting_is_one_clear_line(tmp_path: Path) -> None:
    out = run_cli(["sim", *PX4, "--report", str(tmp_path / "r")], env={PX4_SITL_ENV: ""})
    assert_one_line_error(out, PX4_SITL_ENV, "is not set")
    out = run_cli(
        ["sim", *PX4, "--report", str(tmp_path / "r")],
        env={PX4_SITL_ENV: str(tmp_path / "nowhere")},
    )
    assert_one_line_error(out, "no such file or folder")


def test_unknown_autopilot_and_both_sources_are_errors(px4_env: dict[str, str]) -> None:
    assert_one_line_error(run_cli(["sim", "--autopilot", "ardupilot"], env=px4_env), "ardupilot")
    assert_one_line_error(run_cli(["sim", *PX4, *EXTERNAL], env=px4_env), "--external-vehicles")


def test_sim_only_faults_are_named() -> None:
    sc = parse_scenario(
        {
            "faults": [
                {"kind": "gust", "when": {"at_s": 5}, "speed_m_s": 3},
                {"kind": "marker_occlusion", "when": {"at_s": 5}, "fraction": 0.5},
            ]
        }
    )
    why = px4_incompatible(sc)
    assert why is not None and "gust" in why and "marker_occlusion" not in why
    assert px4_incompatible(Scenario()) is None  # the nominal scenario flies on PX4


async def test_battery_drain_on_px4_sets_the_battery_simulators_parameters() -> None:
    """On PX4 SITL the fault is two parameters of PX4's battery simulator, set through its
    shell: the floor, and the drain time (seconds from full to empty) from the rate."""
    import asyncio

    from aerobridge.geometry import GeoPoint
    from aerobridge.sim.px4_world import TruthVehicle

    class _Sitl:
        def __init__(self) -> None:
            self.set: list[dict[str, float]] = []
            self.done = asyncio.Event()

        async def set_params(self, params: dict[str, float]) -> None:
            self.set.append(dict(params))
            self.done.set()

    sitl = _Sitl()
    home = GeoPoint(47.0, 8.0, 400.0)
    v = TruthVehicle(lambda: None, home, home, lambda: 0.0, sitl=sitl)  # type: ignore[arg-type]
    v.battery_drain(6.0, 20.0)
    await asyncio.wait_for(sitl.done.wait(), 5.0)
    assert sitl.set == [{"SIM_BAT_MIN_PCT": 6.0, "SIM_BAT_DRAIN": 5.0}]

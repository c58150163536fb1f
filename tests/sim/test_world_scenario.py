"""Scenario documents: the shipped files validate, bad ones are named errors, the schema is current."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from aerobridge.sim.scenario import (
    Gust,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
    scenario_json_schema,
    with_overrides,
)

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_scenarios_validate(path: Path) -> None:
    scenario = load_scenario(path)
    assert scenario.version == 1
    assert scenario.name == path.stem


def test_there_are_a_handful() -> None:
    assert len(list(SCENARIOS.glob("*.yaml"))) >= 5


def test_schema_file_is_current() -> None:
    shipped = json.loads((SCENARIOS / "scenario.schema.json").read_text())
    assert shipped == scenario_json_schema()


def test_faults_are_discriminated_by_kind() -> None:
    s = parse_scenario(
        {
            "faults": [
                {"kind": "gust", "when": {"at_s": 3}, "speed_m_s": 5, "duration_s": 2},
                {"kind": "camera_drop", "when": {"on_phase": "lock"}},
            ]
        }
    )
    assert isinstance(s.faults[0], Gust)
    assert s.faults[1].when.on_phase == "lock"


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ({"version": 2}, "version"),
        ({"wind": {"speed_m_s": -1}}, "wind.speed_m_s"),
        ({"windd": {}}, "windd"),
        ({"faults": [{"kind": "nope", "when": {"at_s": 0}}]}, "faults.0"),
        ({"faults": [{"kind": "camera_drop", "when": {}}]}, "faults.0.camera_drop.when"),
        ({"faults": [{"kind": "camera_drop", "when": {"at_s": 1, "on_phase": "x"}}]}, "when"),
        ({"vehicles": {"px4_params": {"ebs": {"com_low_bat_act": 3}}}}, "px4_params.ebs"),
        ({"vehicles": {"px4_params": {"ebs": {"COM_LOW_BAT_ACT": "nan"}}}}, "COM_LOW_BAT_ACT"),
        ({"vehicles": {"px4_params": {"chase": {"COM_LOW_BAT_ACT": 3}}}}, "px4_params.chase"),
        ({"ebs_mission": {"hold_accel": {"kv_1_s": -1}}}, "ebs_mission.hold_accel.kv_1_s"),
        ({"ebs_mission": {"hold_accel": {"kv_1_s": "nan"}}}, "ebs_mission.hold_accel.kv_1_s"),
        ({"ebs_mission": {"nope": 1}}, "ebs_mission.nope"),
        ({"ebs_mission": {"system_id": 3}}, "system id"),
        (
            {"faults": [{"kind": "battery_drain", "to_percent": 120, "when": {"at_s": 0}}]},
            "to_percent",
        ),
    ],
)
def test_bad_documents_name_the_field(doc: dict, field: str) -> None:
    with pytest.raises(ScenarioError) as err:
        parse_scenario(doc, "bad.yaml")
    assert "bad.yaml" in str(err.value)
    assert field in str(err.value)


def test_overrides_apply_and_revalidate() -> None:
    s = with_overrides(Scenario(), seed=7, wind_m_s=4.0, gust_m_s=1.5, receiver_distance_m=30.0)
    assert (s.seed, s.wind.speed_m_s, s.wind.gust_sigma_m_s) == (7, 4.0, 1.5)
    assert s.receiver_start().north_m == pytest.approx(30.0)
    with pytest.raises(Exception):  # noqa: B017 - pydantic's ValidationError
        with_overrides(Scenario(), wind_m_s=-3.0)


def test_wind_direction_is_meteorological() -> None:
    n, e, _ = Scenario.model_validate(
        {"wind": {"speed_m_s": 4, "from_direction_deg": 270}}
    ).wind.steady_ned_m_s()
    assert e == pytest.approx(4.0)
    assert n == pytest.approx(0.0, abs=1e-9)


def test_sim_cli_bad_scenario_is_exit_code_2(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from aerobridge.cli import app

    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nwind: {speed_m_s: -4}\n")
    result = CliRunner().invoke(app, ["sim", "--scenario", str(bad), "--report", str(tmp_path)])
    assert result.exit_code == 2
    assert "wind.speed_m_s" in result.output


def test_scenario_schema_command_prints_the_schema() -> None:
    from typer.testing import CliRunner

    from aerobridge.cli import app

    result = CliRunner().invoke(app, ["sim", "scenario-schema"])
    assert result.exit_code == 0
    assert json.loads(result.output) == scenario_json_schema()


def test_camera_errors_come_from_the_scenario_and_ideal_turns_them_off() -> None:
    from aerobridge.sim.camera_errors import IDEAL
    from aerobridge.sim.scenario import camera_error_spec, parse_scenario

    a = camera_error_spec(parse_scenario({"seed": 4}))
    assert not a.ideal and a.mount_error_deg is None  # drawn per run by the camera
    assert (a.latency_s, a.jitter_s) == (0.015, 0.002)
    fixed = camera_error_spec(parse_scenario({"seed": 4, "camera": {"mount_error_deg": [0, 8, 0]}}))
    assert fixed.mount_error_deg == (0.0, 8.0, 0.0)
    assert camera_error_spec(parse_scenario({"seed": 4, "ideal": True})) == IDEAL


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ({"camera": {"mount_error_deg": [0, 30, 0]}}, "camera.mount_error_deg.1"),
        ({"camera": {"mount_error_deg": [0, 1]}}, "camera.mount_error_deg"),
        ({"camera": {"focal_error_frac": 0.5}}, "camera.focal_error_frac"),
        ({"camera": {"distortion_residual_px": -1}}, "camera.distortion_residual_px"),
        ({"camera": {"capture_jitter_ms": -1}}, "camera.capture_jitter_ms"),
        ({"handoff": {"envelope": {"lateral_m": -0.01}}}, "handoff.envelope.lateral_m"),
        ({"handoff": {"friction": 1.0}}, "handoff.friction"),
        ({"ideal": "yes please"}, "ideal"),
    ],
)
def test_bad_sensor_and_handoff_fields_name_the_field(doc: dict, field: str) -> None:
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        parse_scenario(doc, "bad.yaml")


def test_handoff_overrides_reach_the_physics() -> None:
    from aerobridge.sim.scenario import handoff_physics_params

    default = handoff_physics_params(parse_scenario({}))
    p = handoff_physics_params(
        parse_scenario({"handoff": {"friction": 0.5, "envelope": {"lateral_m": 0.005}}})
    )
    assert p.envelope.lateral_m == 0.005 and p.envelope.gap_m == default.envelope.gap_m
    assert p.geometry.friction == 0.5
    assert with_overrides(parse_scenario({}), ideal=True).ideal


def test_ideal_reaches_the_world_vehicles_when_they_take_it() -> None:
    """``--ideal`` goes to ``SimVehicleParams.ideal`` (the vehicle's estimator errors) on a
    vehicle that has the switch; one without it has perfect telemetry anyway."""
    from dataclasses import fields

    from aerobridge.geometry import GeoPoint
    from aerobridge.sim.orchestrate_parts import world_vehicles
    from aerobridge.sim.vehicle import SimVehicleParams

    origin = GeoPoint(47.0, 8.0, 400.0)
    for ideal in (False, True):
        vehicles, _ = world_vehicles(parse_scenario({"ideal": ideal}), origin, free_ports=True)
        for v in vehicles.values():
            if "ideal" in {f.name for f in fields(SimVehicleParams)}:
                assert vars(v.params)["ideal"] is ideal
            else:
                assert v.params.gps_error  # today's sensors: GPS error only


def test_autopilot_params_reach_both_vehicles_and_unknown_ones_are_one_error() -> None:
    from aerobridge.geometry import GeoPoint
    from aerobridge.sim.orchestrate_parts import SimRunError, world_vehicles

    sc = parse_scenario(
        {
            "vehicles": {
                "px4_params": {"ebs": {"COM_LOW_BAT_ACT": 3}, "receiver": {"BAT_CRIT_THR": 0.1}}
            }
        }
    )
    params = sc.autopilot_params()
    assert params["ebs"] == {"COM_LOW_BAT_ACT": 3.0}
    assert params["receiver"]["BAT_CRIT_THR"] == 0.1
    assert params["receiver"]["MIS_TAKEOFF_ALT"] == sc.vehicles.receiver_hover_altitude_m
    origin = GeoPoint(47.0, 8.0, 400.0)
    vehicles, _ = world_vehicles(sc, origin, free_ports=True)
    assert vehicles["ebs"].px4_params.get("COM_LOW_BAT_ACT") == 3.0
    assert vehicles["receiver"].px4_params.get("BAT_CRIT_THR") == pytest.approx(0.1)
    unknown = parse_scenario({"vehicles": {"px4_params": {"ebs": {"SIH_WIND_N": 1.0}}}})
    with pytest.raises(SimRunError, match="no parameter SIH_WIND_N"):
        world_vehicles(unknown, origin, free_ports=True)


def test_the_scenarios_mission_settings_reach_the_ebs_config() -> None:
    from aerobridge.config import AppConfig
    from aerobridge.sim.orchestrate_parts import with_scenario_mission

    sc = parse_scenario({"ebs_mission": {"hold_accel": {"enabled": True, "kv_1_s": 3.5}}})
    doc = {
        "version": 1,
        "role": "ebs",
        "mission": with_scenario_mission({"system_id": 2}, sc.ebs_mission),
    }
    m = AppConfig.model_validate(doc).mission
    assert m.hold_accel.enabled and m.hold_accel.kv_1_s == 3.5 and m.system_id == 2
    assert not AppConfig.model_validate({"version": 1, "role": "ebs"}).mission.hold_accel.enabled

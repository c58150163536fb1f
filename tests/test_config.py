from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from aerobridge.cli import app
from aerobridge.config import AppConfig, ConfigError, load_config


def test_defaults_match_paper_hardware() -> None:
    cfg = load_config(None, environ={})
    assert cfg.airframe.frame_diagonal_mm == 695.0
    assert cfg.airframe.prop_diameter_in == 13.0
    assert cfg.airframe.ebs_slide_length_mm == 230.0
    assert cfg.airframe.receiver_slide_length_mm == 210.0
    assert cfg.camera.mount.pitch_down_deg == 45.0
    assert cfg.mission.handoff.vertical_separation_m == 0.5
    assert cfg.mission.handoff.horizontal_separation_m == 0.5


def test_yaml_toml_and_env_override(tmp_path: Path) -> None:
    y = tmp_path / "c.yaml"
    y.write_text("flight:\n  connection_url: udpin://0.0.0.0:14541\n")
    assert load_config(y, environ={}).flight.connection_url == "udpin://0.0.0.0:14541"
    t = tmp_path / "c.toml"
    t.write_text("[flight]\nconnect_timeout_s = 5.5\n")
    assert load_config(t, environ={}).flight.connect_timeout_s == 5.5
    env = {"AEROBRIDGE__FLIGHT__CONNECT_TIMEOUT_S": "7", "OTHER": "x"}
    assert load_config(t, environ=env).flight.connect_timeout_s == 7.0


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("flight:\n  connect_timeout_s: -1\n", "flight.connect_timeout_s"),
        ("flight:\n  conect_timeout_s: 1\n", "flight.conect_timeout_s"),
        ("- a\n- b\n", "top level must be a mapping"),
        ("flight: [\n", "not valid"),
    ],
)
def test_bad_file_names_file_and_field(tmp_path: Path, text: str, needle: str) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_config(p, environ={})
    assert str(p) in str(exc.value)
    assert needle in str(exc.value)


def test_cli_config_show_schema_and_exit_code(tmp_path: Path) -> None:
    runner = CliRunner()
    shown = runner.invoke(app, ["config", "show", "--json"])
    assert shown.exit_code == 0, shown.output
    assert json.loads(shown.stdout)["airframe"]["frame_diagonal_mm"] == 695.0
    schema = runner.invoke(app, ["config", "schema"])
    assert schema.exit_code == 0
    assert json.loads(schema.stdout)["title"] == "AppConfig"
    bad = tmp_path / "bad.yaml"
    bad.write_text("mission:\n  lock_tolerance_m: zero\n")
    res = runner.invoke(app, ["config", "show", "--config", str(bad)])
    assert res.exit_code == 2
    assert "mission.lock_tolerance_m" in res.stderr
    assert AppConfig().role == "ebs"

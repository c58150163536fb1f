from __future__ import annotations

from pathlib import Path

import pytest

from aerobridge.config import ConfigError, load_config


def test_keepout_reaching_the_handoff_pose_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("mission:\n  safety:\n    keepout_radius_m: 0.6\n")
    with pytest.raises(ConfigError, match="keep-out") as exc:
        load_config(p, environ={})
    assert str(p) in str(exc.value)


@pytest.mark.parametrize(
    "text",
    [
        "mission:\n  safety:\n    min_above_receiver_m: 0.5\n",  # the handoff is 0.5 m above
        "mission:\n  safety:\n    min_above_receiver_m: .nan\n",
        "mission:\n  safety:\n    stale_retreat_m_s: -0.1\n",
        "mission:\n  ebs:\n    prepare_attempts: 0\n",
    ],
)
def test_a_height_guard_or_retry_that_cannot_work_is_refused(tmp_path: Path, text: str) -> None:
    p = tmp_path / "c.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_config(p, environ={})
    assert str(p) in str(exc.value) and "\n" not in str(exc.value).strip()


def test_precedence_file_then_overrides_then_environment(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("flight:\n  connect_timeout_s: 1\n")
    env = {"AEROBRIDGE__FLIGHT__CONNECT_TIMEOUT_S": "3"}
    cfg = load_config(p, environ=env, overrides={"flight": {"connect_timeout_s": 2}})
    assert cfg.flight.connect_timeout_s == 3.0


def test_fleet_system_id_out_of_range_names_the_field(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("link:\n  fleet_system_ids: [1, 256]\n")
    with pytest.raises(ConfigError, match=r"link\.fleet_system_ids.*256"):
        load_config(p, environ={})


def test_a_bad_environment_override_names_the_variable(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("flight:\n  connect_timeout_s: 5\n")
    env = {"AEROBRIDGE__FLIGHT__CONNECT_TIMEOUT_S": "-1"}
    with pytest.raises(ConfigError, match="AEROBRIDGE__FLIGHT__CONNECT_TIMEOUT_S") as exc:
        load_config(p, environ=env)
    assert "flight.connect_timeout_s" in str(exc.value)

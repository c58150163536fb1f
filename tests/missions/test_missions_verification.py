"""Request verification, and `aerobridge ebs check` reporting every item."""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from aerobridge.cli import app
from aerobridge.config.mission import MissionConfig, VerificationConfig
from aerobridge.missions.verification import EbsCapacity, required_battery_percent, verify_request

CFG = VerificationConfig()
HOME = np.zeros(3)
FLEET = [2, 3]


def _cap(battery: float = 95.0, free: int = 3) -> EbsCapacity:
    return EbsCapacity(battery, np.zeros(3), HOME, free)


@pytest.mark.parametrize(
    ("sender", "signed", "p_rec", "wind", "cap", "reason"),
    [
        (2, True, np.array([100.0, 0, -10]), 2.0, _cap(), None),
        (2, False, np.array([100.0, 0, -10]), 2.0, _cap(), "not signed with the fleet key"),
        (9, True, np.array([100.0, 0, -10]), 2.0, _cap(), "system 9 is not in the fleet"),
        (2, True, np.array([2000.0, 0, -10]), 2.0, _cap(), "out of range: 2000 m > 1500 m"),
        (2, True, np.array([100.0, 0, -10]), 2.0, _cap(free=0), "no charged battery"),
        (2, True, np.array([1400.0, 0, -10]), 2.0, _cap(battery=50.0), "EBS battery 50 %"),
        (2, True, np.array([100.0, 0, -10]), 6.5, _cap(), "wind 6.5 m/s > 4.0 m/s"),
    ],
)
def test_verify_request(
    sender: int, signed: bool, p_rec: np.ndarray, wind: float, cap: EbsCapacity, reason: str | None
) -> None:
    got = verify_request(sender, signed, FLEET, p_rec, wind, cap, CFG)
    if reason is None:
        assert got is None
    else:
        assert got is not None and got.startswith(reason)


def test_round_trip_energy_grows_with_distance() -> None:
    near = required_battery_percent(HOME, np.array([100.0, 0, 0]), HOME, CFG)
    far = required_battery_percent(HOME, np.array([1000.0, 0, 0]), HOME, CFG)
    # 1800 m more of round trip at 5 m/s and 4 %/min is 24 % more.
    assert far - near == pytest.approx(24.0)
    assert near > CFG.reserve_percent


def test_lock_tolerance_cannot_be_looser_than_the_paper() -> None:
    with pytest.raises(ValueError):
        MissionConfig(lock_tolerance_m=0.05)
    with pytest.raises(ValueError):
        MissionConfig(lock_hold_s=0.2)
    with pytest.raises(ValueError, match="keepout"):
        MissionConfig.model_validate({"safety": {"keepout_radius_m": 0.48}})


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _closed_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_ebs_check_reports_every_item(tmp_path: Path) -> None:
    cfg = tmp_path / "ebs.yaml"
    cfg.write_text(
        "role: ebs\n"
        f"flight: {{connection_url: 'udpin://127.0.0.1:{_free_udp_port()}', connect_timeout_s: 0.5}}\n"
        f"camera: {{source: 'sim://127.0.0.1:{_closed_tcp_port()}'}}\n"
        f"payload: {{url: 'socket://127.0.0.1:{_closed_tcp_port()}'}}\n"
        f"link: {{url: 'udp://127.0.0.1:{_free_udp_port()}', key_file: '{tmp_path / 'none.key'}'}}\n"
        f"log: {{flight_log_dir: '{tmp_path / 'logs'}'}}\n"
    )
    result = CliRunner().invoke(app, ["ebs", "check", "--config", str(cfg), "--timeout", "10"])
    assert result.exit_code == 1, result.output
    lines = result.stdout.strip().splitlines()
    names = [line.split("]", 1)[1].split()[0] for line in lines[:-1]]
    assert names == [
        "config",
        "vehicle",
        "battery",
        "calibration",
        "board",
        "camera",
        "payload",
        "link",
        "link",
    ]
    verdicts = {
        line.split("]", 1)[1].strip().split("  ")[0]: line[1:6].strip() for line in lines[:-1]
    }
    assert verdicts["config"] == "GO" and verdicts["board"] == "GO"
    assert verdicts["calibration"] == "WARN"
    assert verdicts["vehicle"] == "NO-GO" and verdicts["payload"] == "NO-GO"
    assert verdicts["link key"] == "NO-GO"
    assert lines[-1] == "NO-GO"

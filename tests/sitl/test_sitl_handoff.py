"""One full handoff on two PX4 v1.16 SITL (SIH) autopilots: ``aerobridge sim --autopilot px4``.

The world's account is judged on PX4's ground truth: the battery delivered, or (the mission
aborted) a named safe state with no battery lost; the keep-out never entered; the minimum
separation measured; each PX4's ULog kept in the run folder and PX4 stopped. One run (the
suite's time budget on 2 cores): about 1-3 minutes. Skips, saying why, without
``AEROBRIDGE_PX4_SITL``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from aerobridge.missions.outcomes import SafeState
from aerobridge.sim.orchestrate import SimOptions, run_sim
from aerobridge.sim.px4_sitl import Px4NotFound, find_px4, instance_free
from aerobridge.sim.px4_world import INSTANCE_PAIRS
from aerobridge.sim.scenario import Scenario

SAFE_STATES = {s.value for s in SafeState}


# The lock's budget here: issue 10's target (locked within 15 s of acquiring the board) three
# times over, not the field default of 90 s; the suite's 20 minutes on 2 cores cannot spend
# 2-3 minutes on a lock that does not converge (on PX4 it has not yet: docs/control.md). The
# apps take it as a config override from the environment, as an integrator's would.
LOCK_BUDGET = {"AEROBRIDGE__MISSION__TIMEOUTS__LOCK_S": "45"}


@pytest.mark.sitl
@pytest.mark.timeout(420)  # the scenario's own 300 s, PX4's start and stop
async def test_handoff_on_two_px4_sitl(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for name, value in LOCK_BUDGET.items():
        monkeypatch.setenv(name, value)
    try:
        install = find_px4()
    except Px4NotFound as err:
        pytest.skip(str(err))
    if not any(all(instance_free(i) for i in pair) for pair in INSTANCE_PAIRS):
        pytest.skip(f"PX4 SITL instance pairs {INSTANCE_PAIRS} all busy on this host")
    run_dir = tmp_path / "run"
    result = await run_sim(
        SimOptions(
            scenario=Scenario(seed=1, timeout_s=300.0),  # it ran 236 s once (2026-12-21)
            run_dir=run_dir,
            free_ports=True,
            html_report=False,
            autopilot="px4",
            px4_install=install,
        )
    )
    s = result.summary
    assert s == json.loads((run_dir / "summary.json").read_text())
    assert s["autopilot"] == "px4"
    b = s["batteries"]
    assert b["conserved"], b
    if s["outcome"] == "delivered":
        assert b["received"] == 1 and b["receiver_ir"] and b["dropped"] == 0
        assert result.exit_code == 0
    else:
        # Not delivered (the lock is still being made robust to PX4): then a named safe state,
        # and nothing lost.
        assert s["outcome"] in SAFE_STATES, s["outcome"]
        assert b["dropped"] == 0 and b["in_transit"] == 0, b
    # From PX4's ground truth, not the apps' telemetry. Never within 0.4 m of the receiver in
    # 3-D. The column itself (0.4 m round the receiver's axis, 0.1 m inside the handoff pose)
    # is still grazed by PX4's unseen 0.3 m/s drift at the hold (docs/control.md, an open
    # defect): counted in the summary, asserted on the ideal-sensor run.
    assert s["min_separation_m"] is not None and s["min_separation_m"] > 0.4
    truth = [json.loads(line) for line in (run_dir / "world-truth.jsonl").open()]
    flying = [e for e in truth if e.get("event") == "world.truth" and e["receiver_p_ned_m"][2] < -3]
    assert flying, "the receiver never took off (PX4's ground truth)"
    # Both PX4s stopped, each ULog kept.
    px4 = s["px4"]
    assert set(px4["exit_codes"]) == {"ebs", "receiver"}
    assert all(code is not None for code in px4["exit_codes"].values())
    for name in ("ebs", "receiver"):
        assert px4["ulogs"][name], f"no ULog of the {name}'s PX4"
        for rel in px4["ulogs"][name]:
            ulog = run_dir / rel
            assert ulog.stat().st_size > 10_000
            assert ulog.read_bytes()[:7] == b"ULog\x01\x12\x35"  # ULog file magic
    # PX4's estimate against SIH's truth, read back from each ULog (pyulog).
    for name in ("ebs", "receiver"):
        est = px4["estimator"][name]
        assert est["ground_truth"], est
        assert 0.0 <= est["heading_error_deg"]["max"] < 90.0
        assert est["position_error_horizontal_m"]["max"] < 10.0
        assert (run_dir / "ulog" / f"{name}.png").stat().st_size > 0
    for pair in INSTANCE_PAIRS:
        assert all(instance_free(i) for i in pair) or pair != tuple(px4["instances"].values())

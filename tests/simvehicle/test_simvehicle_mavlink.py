"""The vehicle's MAVLink contract seen from a raw pymavlink client on real UDP: offboard entry
and loss, duplicate commands, parameters, requested messages, link drop."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
import struct
from collections.abc import AsyncIterator, Callable
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from aerobridge.sim.px4_autopilot import ACCEPTED
from aerobridge.sim.px4_modes import Px4Mode
from aerobridge.sim.px4_server import setpoint_from_message
from aerobridge.sim.vehicle import SimVehicle, SimVehicleParams

from .conftest import WAIT_S, fast_params, free_udp_port, until

OFFBOARD = Px4Mode.OFFBOARD.custom_mode
HOLD = Px4Mode.HOLD.custom_mode


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, client: RawGcs) -> None:
        self.client = client

    def datagram_received(self, data: bytes, addr: Any) -> None:
        for msg in self.client.parser.parse_buffer(data) or []:
            for q in list(self.client.queues):
                q.put_nowait(msg)


class RawGcs:
    """A minimal ground station: sends MAVLink 2 as sysid 245 and fans received messages out."""

    def __init__(self, port: int, vehicle_port: int) -> None:
        self.port = port
        self.vehicle = ("127.0.0.1", vehicle_port)
        self.parser = mavlink.MAVLink(None, 245, 190)
        self.parser.robust_parsing = True
        self.out = mavlink.MAVLink(self, 245, 190)
        self.queues: list[asyncio.Queue[Any]] = []
        self.transport: asyncio.DatagramTransport | None = None

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        self.transport, _ = await loop.create_datagram_endpoint(
            lambda: _Proto(self), local_addr=("127.0.0.1", self.port)
        )

    def write(self, buf: bytes) -> None:
        assert self.transport is not None
        self.transport.sendto(bytes(buf), self.vehicle)

    def send(self, msg: Any) -> None:
        self.out.send(msg)

    def command(self, cmd: int, *params: float, confirmation: int = 0) -> None:
        p = [*params, *([math.nan] * (7 - len(params)))]
        self.send(self.out.command_long_encode(1, 1, cmd, confirmation, *p))

    def setpoint_body(self, forward_m_s: float, yaw_rate_deg_s: float = 0.0) -> None:
        self.send(
            self.out.set_position_target_local_ned_encode(
                0, 1, 1, 8, 0x5C7, 0, 0, 0, forward_m_s, 0, 0, 0, 0, 0, 0,
                math.radians(yaw_rate_deg_s),
            )
        )  # fmt: skip

    @contextlib.asynccontextmanager
    async def listen(self) -> AsyncIterator[asyncio.Queue[Any]]:
        q: asyncio.Queue[Any] = asyncio.Queue()
        self.queues.append(q)
        try:
            yield q
        finally:
            self.queues.remove(q)

    async def expect(
        self, q: asyncio.Queue[Any], kind: str, ok: Callable[[Any], bool] = lambda m: True
    ) -> Any:
        async def scan() -> Any:
            while True:
                msg = await q.get()
                if msg.get_type() == kind and ok(msg):
                    return msg

        try:
            return await asyncio.wait_for(scan(), WAIT_S)
        except asyncio.TimeoutError as err:
            raise AssertionError(f"no {kind} matching within {WAIT_S} s") from err

    async def ack(self, cmd: int, send: Callable[[], None]) -> int:
        async with self.listen() as q:
            send()
            msg = await self.expect(q, "COMMAND_ACK", lambda m: m.command == cmd)
            return int(msg.result)

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


@pytest.fixture
async def gcs() -> AsyncIterator[tuple[SimVehicle, RawGcs]]:
    port = free_udp_port()
    vehicle = SimVehicle(
        instance=0, listen_port=0, target=("127.0.0.1", port), params=fast_params(), seed=2
    )
    await vehicle.start()
    client = RawGcs(port, vehicle.listen_port)
    await client.open()
    try:
        yield vehicle, client
    finally:
        client.close()
        await vehicle.stop()


async def fly(vehicle: SimVehicle, g: RawGcs) -> None:
    await until(lambda: vehicle.home is not None, "home set")
    assert await g.ack(400, lambda: g.command(400, 1.0)) == mavlink.MAV_RESULT_ACCEPTED
    assert await g.ack(22, lambda: g.command(22)) == mavlink.MAV_RESULT_ACCEPTED
    await until(lambda: vehicle.truth.mode == Px4Mode.HOLD and vehicle.truth.in_air, "hold")


def set_mode(g: RawGcs, mode: Px4Mode) -> Callable[[], None]:
    main, sub = mode.value
    return lambda: g.command(176, 1.0, float(main), float(sub))


async def test_heartbeat_identifies_a_px4_quad_and_requests_are_answered(
    gcs: tuple[SimVehicle, RawGcs],
) -> None:
    vehicle, g = gcs
    async with g.listen() as q:
        hb = await g.expect(q, "HEARTBEAT")
        assert (hb.type, hb.autopilot) == (2, 12)
        assert hb.base_mode & 1 and not hb.base_mode & 128
        assert hb.custom_mode == HOLD
        await until(lambda: vehicle.home is not None, "home set")
        g.command(512, 242.0)
        home = await g.expect(q, "HOME_POSITION")
        assert home.latitude == pytest.approx(47.397742e7, abs=500)
        g.command(512, 148.0)
        ver = await g.expect(q, "AUTOPILOT_VERSION")
        assert ver.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        status = await g.expect(q, "SYS_STATUS")
        assert status.onboard_control_sensors_health & (1 << 28)  # prearm checks pass
        assert status.onboard_control_sensors_health & 32  # GPS
        ext = await g.expect(q, "EXTENDED_SYS_STATE")
        assert ext.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND


async def test_param_set_is_echoed_and_list_is_complete(gcs: tuple[SimVehicle, RawGcs]) -> None:
    vehicle, g = gcs
    async with g.listen() as q:
        g.send(g.out.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 4.5, 9))
        echo = await g.expect(q, "PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT")
        assert echo.param_value == pytest.approx(4.5)
        assert vehicle.px4_params.get("MIS_TAKEOFF_ALT") == pytest.approx(4.5)
        g.send(g.out.param_request_read_encode(1, 1, b"MAV_SYS_ID", -1))
        sysid = await g.expect(q, "PARAM_VALUE", lambda m: m.param_id == "MAV_SYS_ID")
        assert sysid.param_type == 6  # INT32, bytewise-encoded like PX4
        assert int.from_bytes(struct.pack("<f", sysid.param_value), "little") == 1
        g.send(g.out.param_request_list_encode(1, 1))
        seen: set[int] = set()
        while len(seen) < len(vehicle.px4_params):
            m = await g.expect(q, "PARAM_VALUE")
            seen.add(m.param_index)
            assert m.param_count == len(vehicle.px4_params)


async def test_retried_command_is_answered_again_without_rerunning(
    gcs: tuple[SimVehicle, RawGcs],
) -> None:
    vehicle, g = gcs
    await until(lambda: vehicle.home is not None, "home set")
    assert await g.ack(400, lambda: g.command(400, 1.0)) == mavlink.MAV_RESULT_ACCEPTED
    vehicle.autopilot.state.armed = False  # as if disarmed meanwhile: a retry must not re-arm
    result = await g.ack(400, lambda: g.command(400, 1.0, confirmation=1))
    assert result == mavlink.MAV_RESULT_ACCEPTED
    assert not vehicle.truth.armed


async def test_offboard_needs_a_setpoint_stream_and_is_left_after_com_of_loss_t(
    gcs: tuple[SimVehicle, RawGcs],
) -> None:
    vehicle, g = gcs
    await fly(vehicle, g)
    rejected = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert await g.ack(176, set_mode(g, Px4Mode.OFFBOARD)) == rejected  # no stream
    g.setpoint_body(0.0)
    assert await g.ack(176, set_mode(g, Px4Mode.OFFBOARD)) == rejected  # one setpoint only

    async def stream(forward_m_s: float, stop: asyncio.Event) -> None:
        while not stop.is_set():
            g.setpoint_body(forward_m_s, 30.0)
            await asyncio.sleep(0.05)  # a 20 Hz setpoint stream, as MAVSDK sends

    stop = asyncio.Event()
    task = asyncio.create_task(stream(1.0, stop))
    try:
        await asyncio.sleep(0.3)  # let the stream establish (a producer's pace, not a sync)
        assert await g.ack(176, set_mode(g, Px4Mode.OFFBOARD)) == mavlink.MAV_RESULT_ACCEPTED
        await until(lambda: vehicle.truth.mode == Px4Mode.OFFBOARD, "offboard")
        await until(lambda: abs(vehicle.truth.yaw_deg) > 10.0, "yaw rate flown")
    except BaseException:
        stop.set()
        await task
        raise
    async with g.listen() as q:
        stop.set()
        await task
        loop = asyncio.get_running_loop()
        t_stop = loop.time()
        # PX4 v1.16 without RC (COM_OBL_RC_ACT 0): lands where it is.
        await until(lambda: vehicle.truth.mode == Px4Mode.LAND, "offboard loss -> land")
        assert loop.time() - t_stop > 0.7  # COM_OF_LOSS_T is 1 s: not before
        await g.expect(q, "STATUSTEXT", lambda m: m.text == "Failsafe activated")
        await g.expect(q, "STATUSTEXT", lambda m: "Landing at current position" in m.text)
        await g.expect(q, "HEARTBEAT", lambda m: m.custom_mode == Px4Mode.LAND.custom_mode)
    await until(lambda: float(np.linalg.norm(vehicle.truth.v_ned_m_s[:2])) < 0.15, "stopped")


def sent_before(msgs: list[Any], next_seq: int) -> bool:
    """Every message was sent before the vehicle's MAVLink sequence reached ``next_seq``."""
    return all(0 < (next_seq - m.get_seq()) % 256 <= 128 for m in msgs)


async def test_link_down_silences_the_vehicle_both_ways(gcs: tuple[SimVehicle, RawGcs]) -> None:
    vehicle, g = gcs
    async with g.listen() as q:
        await g.expect(q, "HEARTBEAT")
        vehicle.set_link_up(False)
        # Datagrams already on their way may still arrive; what the vehicle sends from now on
        # would carry sequence numbers from here (a wall-clock window alone would race them).
        assert vehicle._endpoint is not None
        next_seq = vehicle._endpoint.mav.seq
        g.command(400, 1.0)
        await asyncio.sleep(0.3)  # the window in which nothing new may arrive
        late = []
        while not q.empty():
            late.append(q.get_nowait())
        assert sent_before(late, next_seq), [(m.get_type(), m.get_seq()) for m in late]
        assert not vehicle.truth.armed  # the command never got through
        assert vehicle._endpoint.mav.seq == next_seq  # and nothing was sent meanwhile
        vehicle.set_link_up(True)
        await g.expect(q, "ATTITUDE")


async def test_gcs_gets_the_streams_and_forwarded_companion_status_text() -> None:
    companion_port, gcs_port = free_udp_port(), free_udp_port()
    vehicle = SimVehicle(
        instance=1,
        listen_port=0,
        target=("127.0.0.1", companion_port),
        params=dataclasses.replace(fast_params(), gcs=("127.0.0.1", gcs_port)),
    )
    await vehicle.start()
    companion = RawGcs(companion_port, vehicle.listen_port)
    gcs = RawGcs(gcs_port, vehicle.listen_port)
    await companion.open()
    await gcs.open()
    try:
        async with gcs.listen() as q:
            hb = await gcs.expect(q, "HEARTBEAT")
            assert hb.get_srcSystem() == 2
            companion.send(companion.out.statustext_encode(6, b"EBS: lock acquired"))
            text = await gcs.expect(q, "STATUSTEXT", lambda m: m.get_srcSystem() == 245)
            assert text.text == "EBS: lock acquired"
    finally:
        companion.close()
        gcs.close()
        await vehicle.stop()


def _hostile_setpoint(**fields: float) -> Any:
    f = {"x": math.nan, "y": math.nan, "z": math.nan, "vx": math.nan, "vy": math.nan}
    f.update({"vz": math.nan, "afx": 0.0, "afy": 0.0, "afz": 0.0, "yaw": 0.0, "yaw_rate": 0.0})
    f.update(fields)
    return mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, 1, int(f.pop("type_mask", 0x800)), **f
    )


def test_non_finite_setpoint_fields_off_the_link_are_no_setpoint() -> None:
    # An infinity is not a setpoint (PX4_ISFINITE): the acceleration-only setpoint keeps its
    # finite axis, a NaN yaw holds the heading, all-infinite fields fly zero velocity.
    sp = setpoint_from_message(_hostile_setpoint(afx=math.inf, afy=1.0, afz=-math.inf), 0.0)
    assert np.isnan(sp.a_ned_m_s2[[0, 2]]).all() and sp.a_ned_m_s2[1] == 1.0
    assert np.isnan(sp.v_ned_m_s).all()
    flat = setpoint_from_message(
        _hostile_setpoint(vx=math.inf, vy=-math.inf, afx=math.inf, afy=math.nan, afz=math.inf), 0.0
    )
    assert np.array_equal(flat.v_ned_m_s, np.zeros(3))

    params = SimVehicleParams(px4_params={"MIS_TAKEOFF_ALT": 3.0}, gps_fix_delay_s=0.2, ideal=True)
    v = SimVehicle(instance=0, params=params, seed=1, run_physics=False)
    dt = 0.01
    for _ in range(50):
        v.step(dt)
    assert v.autopilot.arm(v.sim_time_s(), True, False, v.arming_inputs()) == ACCEPTED
    v.on_armed()
    assert v.autopilot.takeoff(v.sim_time_s()) == ACCEPTED
    for _ in range(1500):
        v.step(dt)
    yaw0 = v.truth.yaw_deg
    hostile = _hostile_setpoint(afx=math.inf, afy=1.0, afz=-math.inf, yaw=math.nan)
    for k in range(300):
        v.autopilot.on_setpoint(setpoint_from_message(hostile, v.sim_time_s()))
        if k == 5:
            v.autopilot.set_mode(v.sim_time_s(), Px4Mode.OFFBOARD)
        v.step(dt)
    tr = v.truth
    assert tr.mode == Px4Mode.OFFBOARD
    assert np.isfinite(tr.p_ned_m).all() and np.isfinite(tr.v_ned_m_s).all()
    assert tr.v_ned_m_s[1] > 0.5  # the finite axis is flown
    assert abs(tr.v_ned_m_s[0]) < 0.05 and abs(tr.v_ned_m_s[2]) < 0.05  # the others: nothing
    assert tr.yaw_deg == pytest.approx(yaw0, abs=0.5)

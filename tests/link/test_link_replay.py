"""Replay-proof signing, in one process over real UDP: rejected frames change nothing, the
future bound, durable leases before acting and before sending, restarts (a "kill" is a session
dropped without its close), the reply address, the reject log, the state file."""

from __future__ import annotations

import asyncio
import json
import os
import socket
from pathlib import Path

import pytest
import structlog
from structlog.testing import capture_logs

from aerobridge.config.link import LinkConfig
from aerobridge.link.codec import encode_payload
from aerobridge.link.errors import StateFileError
from aerobridge.link.factory import build_session
from aerobridge.link.framing import FrameDecoder, FrameEncoder
from aerobridge.link.keys import write_key_file
from aerobridge.link.lossy_relay import free_udp_port
from aerobridge.link.messages import HandoffDone, HandoffPrepare, Ping
from aerobridge.link.session import Incoming, LinkSession, SystemWallClock
from aerobridge.link.signing import TICKS_PER_S, SigningState, unix_to_ticks
from aerobridge.link.state import SigningTimestamps, TimestampStore
from aerobridge.link.transport import UdpTransport
from tests.link.link_harness import EBS_ID, KEY, RX_ID, fast_config, session_pair

WAIT_S = 30.0
NOW = 1_800_000_000.0
PTYPE = 32900


def _frame(sysid: int, now: float, rid: int = 1, target: int = EBS_ID, key: bytes = KEY) -> bytes:
    enc = FrameEncoder(sysid, 191, PTYPE, SigningState(key))
    return enc.encode(encode_payload(rid, HandoffDone(request_id=rid)), target, now)


async def _incoming(session: LinkSession) -> Incoming:
    while True:
        event = await asyncio.wait_for(session.next_event(), WAIT_S)
        if isinstance(event, Incoming):
            return event


# -- rejected frames change no state ------------------------------------------------------------


@pytest.mark.parametrize(
    ("frame", "reason"),
    [
        (_frame(77, NOW), "unknown_system"),  # the fleet key, a system outside the fleet
        (_frame(RX_ID, NOW, target=9), "not_for_us"),
        (_frame(RX_ID, NOW + 55), "future"),
        (_frame(RX_ID, NOW, key=bytes(32)), "bad_signature"),
    ],
)
def test_a_rejected_frame_changes_no_state(frame: bytes, reason: str) -> None:
    signing = SigningState(KEY, max_future_s=2.0)
    dec = FrameDecoder(EBS_ID, [EBS_ID, RX_ID], PTYPE, signing)
    before = signing.snapshot()
    assert dec.feed_datagram(frame, NOW) == []
    assert dec.rejects == {reason: 1}
    assert signing.snapshot() == before  # no stream added, our timestamp not moved


def test_an_authentic_frame_with_an_invalid_payload_changes_no_state() -> None:
    from tests.link.test_link_codec import _request_bytes

    signing = SigningState(KEY)
    enc = FrameEncoder(RX_ID, 191, PTYPE, SigningState(KEY))
    bad = enc.encode(_request_bytes(lat=950_000_000), EBS_ID, NOW)
    dec = FrameDecoder(EBS_ID, [EBS_ID, RX_ID], PTYPE, signing)
    assert dec.feed_datagram(bad, NOW) == [] and dec.rejects == {"invalid": 1}
    assert signing.snapshot() == SigningTimestamps()


def test_our_timestamp_never_follows_a_peer() -> None:
    signing = SigningState(KEY, max_future_s=2.0)
    dec = FrameDecoder(EBS_ID, [EBS_ID, RX_ID], PTYPE, signing)
    assert len(dec.feed_datagram(_frame(RX_ID, NOW + 1.5), NOW)) == 1  # a fast clock, in bounds
    assert signing.next_tx_timestamp(NOW) == unix_to_ticks(NOW)


async def test_a_future_frame_does_not_pin_its_stream_over_udp() -> None:
    """One fleet-key frame 55 s ahead used to be accepted (window 60 s) and make every genuine
    frame of its stream a replay for 55 s."""
    async with session_pair(41, loss=0.0, duplicate=0.0) as p:
        # the receiver's stream (system 2, component 191), signed 55 s ahead with the fleet key
        ahead = _frame(RX_ID, p.rx.wall.unix_s() + 55.0)
        p.udp.inject(ahead, p.udp.a)
        await p.rx.command(HandoffPrepare(request_id=2), EBS_ID)  # genuine, right after
        assert (await _incoming(p.ebs)).message == HandoffPrepare(request_id=2)
        assert p.ebs.decoder.rejects["future"] == 1
        assert p.ebs.stats["delivered"] == 1


@pytest.mark.parametrize(("max_future_s", "accepted"), [(1.0, False), (3.0, True)])
def test_the_future_bound_is_the_configured_one(
    tmp_path: Path, max_future_s: float, accepted: bool
) -> None:
    """``link.max_future_s`` (a few seconds, not the 60 s stream window) is what the session
    built from the config enforces; a bound of a minute is refused as configuration."""
    write_key_file(tmp_path / "fleet.key", KEY)
    cfg = fast_config(
        key_file=str(tmp_path / "fleet.key"),
        state_file=str(tmp_path / "state.json"),
        max_future_s=max_future_s,
    )
    wall = _Wall(NOW)
    session = build_session(cfg, EBS_ID, wall=wall)
    wall.t = NOW + 100.0  # well after the start floor
    frames = session.decoder.feed_datagram(_frame(RX_ID, wall.t + 2.0), wall.t)
    assert (len(frames) == 1) is accepted
    assert session.decoder.rejects == ({} if accepted else {"future": 1})
    with pytest.raises(ValueError, match="max_future_s"):
        fast_config(max_future_s=60.0)


# -- the reply address --------------------------------------------------------------------------


async def test_replies_go_to_the_configured_peer_not_to_whoever_resent_a_frame_first() -> None:
    async with session_pair(42, loss=0.0, duplicate=0.0) as p:
        p.udp.blackout = True  # the relay records the receiver's frame but does not pass it on
        task = asyncio.create_task(p.rx.command(HandoffPrepare(request_id=3), EBS_ID))
        while not p.udp.seen:  # noqa: ASYNC110
            await asyncio.sleep(0.005)
        captured = p.udp.seen[0]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as intruder:
            intruder.bind(("127.0.0.1", 0))
            intruder.setblocking(False)
            intruder.sendto(captured, p.udp.a)  # the intruder's copy arrives first
            event = await _incoming(p.ebs)
            assert event.message == HandoffPrepare(request_id=3)  # authentic, so accepted
            # its Ack went out before the delivery: had it gone to the intruder, it is there
            with pytest.raises(BlockingIOError):
                intruder.recv(2048)
        p.udp.blackout = False
        await asyncio.wait_for(task, WAIT_S)  # the receiver gets its ack via the relay


async def test_without_a_configured_peer_a_rejected_frame_redirects_nothing() -> None:
    port_ebs, port_rx = free_udp_port(), free_udp_port()
    cfg = fast_config()
    ebs = LinkSession.from_config(
        cfg, EBS_ID, UdpTransport(("127.0.0.1", port_ebs)), SigningState(KEY), seed=1
    )
    rx = LinkSession.from_config(
        cfg, RX_ID, UdpTransport(("127.0.0.1", port_rx), ("127.0.0.1", port_ebs)),
        SigningState(KEY), seed=2,
    )  # fmt: skip
    async with ebs, rx:
        await rx.command(HandoffPrepare(request_id=1), EBS_ID)
        first = await _incoming(ebs)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as intruder:
            intruder.bind(("127.0.0.1", 0))
            intruder.setblocking(False)
            old = _frame(RX_ID, rx.wall.unix_s() - 3600)  # an hour old: a replay
            intruder.sendto(old, ("127.0.0.1", port_ebs))
            await rx.command(HandoffPrepare(request_id=2), EBS_ID)  # barrier
            await _incoming(ebs)
            assert first.message == HandoffPrepare(request_id=1)
            await ebs.command(HandoffDone(request_id=1), RX_ID)  # a reply: to the receiver
            with pytest.raises(BlockingIOError):
                intruder.recv(2048)
        assert ebs.decoder.rejects["replay"] == 1


# -- the reject log -----------------------------------------------------------------------------


async def test_a_flood_of_forged_datagrams_is_logged_as_counts_not_lines() -> None:
    """60,000 lines in 10 s of unauthenticated flood used to be logged, one per datagram."""
    structlog.reset_defaults()
    async with session_pair(43, loss=0.0, duplicate=0.0) as p:
        with capture_logs() as logs:
            forged = _frame(RX_ID, p.rx.wall.unix_s(), key=bytes(32))
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as flood:
                for i in range(3000):
                    flood.sendto(forged if i % 2 else b"\xfd\x09garbage", p.udp.a)
                    if i % 20 == 0:
                        await asyncio.sleep(0.001)  # let the session read (not a sync)
            await p.rx.command(HandoffPrepare(request_id=1), EBS_ID)  # barrier: read it all
            await p.ebs.close()  # flushes the last counts
        lines = [e for e in logs if e["event"] == "link.rx.rejected"]
        total = sum(sum(e["counts"].values()) for e in lines)
        assert total >= 500  # (the socket drops some of a burst; none is logged singly)
        assert 1 <= len(lines) <= 3, [e["counts"] for e in lines]
        assert {"bad_signature", "malformed"} <= {r for e in lines for r in e["counts"]}


# -- restarts, in-process -----------------------------------------------------------------------


def _restart_config(tmp: Path, port: int = 0, **over: object) -> LinkConfig:
    key = tmp / "fleet.key"
    if not key.exists():
        write_key_file(key, KEY)
    return fast_config(
        url=f"udp://127.0.0.1:{port}",
        peer_address=f"127.0.0.1:{free_udp_port()}",
        key_file=str(key),
        state_file=str(tmp / "state.json"),
        max_future_s=1.0,
        **over,
    )


async def _kill(session: LinkSession) -> None:
    """A crash: tasks stop, the socket closes, nothing is saved on the way out."""
    for task in session._tasks:
        task.cancel()
    await asyncio.gather(*session._tasks, return_exceptions=True)
    await session.transport.close()


class _Wall:
    """A wall clock the test sets (signing timestamps, leases and floors follow it)."""

    def __init__(self, t: float) -> None:
        self.t = t

    def unix_s(self) -> float:
        return self.t


def _signing(session: LinkSession) -> SigningState:
    assert session.decoder.signing is not None
    return session.decoder.signing


async def test_transmit_lease_is_saved_before_the_first_frame(tmp_path: Path) -> None:
    cfg = _restart_config(tmp_path)
    session = build_session(cfg, EBS_ID)
    await session.start()
    saved = TimestampStore(cfg.state_file).load()
    await session.send(Ping(t_wall_s=1.8e9), RX_ID)
    sent = _signing(session).snapshot().tx
    assert 0 < sent <= saved.tx  # what went out was covered on disk before it went
    await _kill(session)
    again = build_session(cfg, EBS_ID)
    assert _signing(again).peek_tx_timestamp(0.0) > sent


async def test_twelve_quick_restarts_do_not_push_our_clock_ahead(tmp_path: Path) -> None:
    """A restart used to add 10 s: after 8 the peer refused everything as `future`."""
    cfg = _restart_config(tmp_path)
    for i in range(12):
        session = build_session(cfg, EBS_ID)
        await session.start()
        await session.send(Ping(t_wall_s=1.8e9), RX_ID)
        if i % 2:
            await _kill(session)
        else:
            await session.close()
    session = build_session(cfg, EBS_ID)
    wall = SystemWallClock().unix_s()
    ahead_ticks = _signing(session).peek_tx_timestamp(wall) - unix_to_ticks(wall)
    assert ahead_ticks / TICKS_PER_S < 1.5  # at most one lease (1 s) ahead, whatever happened


async def test_a_frame_acted_on_before_a_crash_is_a_replay_after_it(tmp_path: Path) -> None:
    cfg = _restart_config(tmp_path, port=free_udp_port())
    wall = _Wall(NOW)
    ebs = build_session(cfg, EBS_ID, wall=wall)
    await ebs.start()
    sender = FrameEncoder(RX_ID, 191, PTYPE, SigningState(KEY))

    def signed(rid: int, t: float) -> bytes:
        return sender.encode(encode_payload(rid, HandoffDone(request_id=rid)), EBS_ID, t)

    to = ("127.0.0.1", int(cfg.url.rsplit(":", 1)[1]))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as radio:
        early = signed(6, NOW + 0.5)  # before our start + max_future_s (1 s): refused
        frame = signed(7, NOW + 1.5)
        wall.t = NOW + 1.0
        radio.sendto(early, to)
        radio.sendto(frame, to)
        assert (await _incoming(ebs)).message == HandoffDone(request_id=7)  # acted on
        assert ebs.decoder.rejects == {"replay": 1}
        floor = TimestampStore(cfg.state_file).load().streams[(0, RX_ID, 191)]
        assert floor >= int.from_bytes(frame[-12:-6], "little")  # durable before delivered
        await _kill(ebs)
        for n, lost in enumerate((False, True)):
            if lost:
                os.unlink(cfg.state_file)
            wall.t = NOW + 10.0 * (n + 1)
            again = build_session(cfg, EBS_ID, wall=wall)
            await again.start()
            fresh = signed(8 + n, wall.t + 1.5)
            wall.t += 1.0
            radio.sendto(frame, to)  # the captured frame, replayed
            radio.sendto(fresh, to)
            assert (await _incoming(again)).message == HandoffDone(request_id=8 + n)
            assert again.decoder.rejects == {"replay": 1}, (lost, again.decoder.rejects)
            assert again.stats["delivered"] == 1
            await _kill(again)


# -- the state file -----------------------------------------------------------------------------


def test_state_is_written_atomically_with_fsync(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    synced: list[str] = []
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        synced.append("dir" if os.path.isdir(f"/proc/self/fd/{fd}") else "file")
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    store = TimestampStore(tmp_path / "sub" / "state.json")
    store.save(SigningTimestamps(tx=5, streams={(0, 2, 191): 9}))
    assert synced == ["file", "dir"]  # the data, then the rename
    assert store.load() == SigningTimestamps(tx=5, streams={(0, 2, 191): 9})
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["state.json"]  # no temp left
    doc = json.loads((tmp_path / "sub" / "state.json").read_text())
    assert doc["format"] == "aerobridge-link-state" and doc["version"] == 2


@pytest.mark.parametrize(
    "content",
    [b"", b"  \n", b"{not json", b"\xff\xfe", b"[]", b'{"format": "x", "version": 9}',
     b'{"format": "aerobridge-link-state", "version": 2, "tx": -1, "streams": []}',
     b'{"format": "aerobridge-link-state", "version": 2, "tx": true, "streams": []}',
     b'{"format": "aerobridge-link-state", "version": 2, "tx": 1, "streams": [{"link_id": 0}]}'],
)  # fmt: skip
def test_a_corrupt_state_file_names_the_file_and_the_recovery(
    tmp_path: Path, content: bytes
) -> None:
    path = tmp_path / "state.json"
    path.write_bytes(content)
    with pytest.raises(StateFileError) as err:
        TimestampStore(path).load()
    message = str(err.value)
    assert str(path) in message and "Recovery: move it aside" in message
    assert "\n" not in message


def test_a_state_far_ahead_of_the_clock_says_to_set_the_clock(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    TimestampStore(path).save(SigningTimestamps(tx=unix_to_ticks(NOW + 10 * 86400)))
    with pytest.raises(StateFileError, match="ahead of this clock; set the clock"):
        TimestampStore(path).load(NOW)


def test_version_1_state_files_load_with_margins(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    path.write_text(json.dumps({"tx": 100, "streams": [
        {"link_id": 0, "sysid": 2, "compid": 191, "timestamp": 50}]}))  # fmt: skip
    state = TimestampStore(path).load()
    assert state.tx == 100 + 10 * TICKS_PER_S
    assert state.streams == {(0, 2, 191): 50 + 2 * TICKS_PER_S}


def test_default_key_and_state_paths_are_under_the_data_folder(tmp_path: Path) -> None:
    default = LinkConfig()
    assert default.key_file.is_absolute() and default.state_file.is_absolute()
    assert default.key_file.parent == default.state_file.parent == default.data_dir.expanduser()
    cfg = LinkConfig(data_dir=tmp_path, key_file=Path("k.key"), state_file=Path("/abs/s.json"))
    assert cfg.key_file == tmp_path / "k.key"
    assert cfg.state_file == Path("/abs/s.json")

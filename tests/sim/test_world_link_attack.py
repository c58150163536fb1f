"""The world's link adversary (``LinkRelay.start_attack``): real UDP sockets, the app's real
decoder with signing. Every injected datagram is refused by its own reason, the genuine frames
still get through once each, and a forged copy never decodes as the message it copies."""

from __future__ import annotations

import asyncio
import time
from collections import Counter

import pytest

from aerobridge.link.codec import encode_payload
from aerobridge.link.framing import FrameDecoder, FrameEncoder
from aerobridge.link.messages import Ping
from aerobridge.link.signing import SigningState
from aerobridge.sim.world_link_relay import (
    ATTACK_KINDS,
    ATTACK_REJECT_REASON,
    LinkRelay,
    unsigned_copy,
)

KEY = bytes(range(32))
EBS, RX, PAYLOAD_TYPE = 1, 2, 32900


class _App(asyncio.DatagramProtocol):
    """A link endpoint that only decodes: every datagram through the app's own checks."""

    def __init__(self) -> None:
        self.decoder = FrameDecoder(EBS, [EBS, RX], PAYLOAD_TYPE, SigningState(KEY))
        self.accepted: list[int] = []
        self.datagrams = 0
        self.got = asyncio.Event()
        self.want = 0

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.datagrams += 1
        for f in self.decoder.feed_datagram(data, time.time()):
            self.accepted.append(f.msg_id)
        if self.datagrams >= self.want:
            self.got.set()


async def _endpoint(loop: asyncio.AbstractEventLoop, proto: asyncio.DatagramProtocol) -> int:
    transport, _ = await loop.create_datagram_endpoint(lambda: proto, local_addr=("127.0.0.1", 0))
    return int(transport.get_extra_info("sockname")[1])


def test_an_unsigned_copy_is_the_same_message_without_a_signature() -> None:
    enc = FrameEncoder(RX, 191, PAYLOAD_TYPE, SigningState(KEY))
    signed = enc.encode(encode_payload(7, Ping(t_wall_s=1.0)), EBS, time.time())
    bare = unsigned_copy(signed)
    assert bare is not None and len(bare) == len(signed) - 13
    assert not bare[2] & 0x01  # no signature flag
    open_decoder = FrameDecoder(EBS, [EBS, RX], PAYLOAD_TYPE, None)  # no signing: parses it
    (frame,) = open_decoder.feed_datagram(bare, time.time())
    assert frame.msg_id == 7 and isinstance(frame.message, Ping)
    assert unsigned_copy(b"\x00\x01garbage") is None


@pytest.mark.asyncio
async def test_a_flood_into_the_ebs_is_refused_kind_by_kind_and_genuine_frames_pass_once() -> None:
    loop = asyncio.get_running_loop()
    app = _App()
    app_port = await _endpoint(loop, app)
    peer = asyncio.DatagramProtocol()
    peer_port = await _endpoint(loop, peer)
    relay = LinkRelay(("127.0.0.1", app_port), ("127.0.0.1", peer_port), seed=3)
    _, port_for_b = await relay.start()
    sender, _ = await loop.create_datagram_endpoint(
        asyncio.DatagramProtocol, local_addr=("127.0.0.1", 0)
    )
    enc = FrameEncoder(RX, 191, PAYLOAD_TYPE, SigningState(KEY))
    try:
        # The receiver's genuine traffic through the relay, so the adversary has frames to copy.
        app.want = 20
        for i in range(20):
            sender.sendto(
                enc.encode(encode_payload(100 + i, Ping(t_wall_s=float(i))), EBS, time.time()),
                ("127.0.0.1", port_for_b),
            )
        await asyncio.wait_for(app.got.wait(), 5.0)
        assert sorted(app.accepted) == list(range(100, 120))
        app.got.clear()
        app.want = app.datagrams + 200
        relay.start_attack("a", 2000.0)
        await asyncio.wait_for(app.got.wait(), 10.0)
        relay.stop_attack()
        injected = Counter(relay.stats.injected["a"])
        assert set(injected) == set(ATTACK_KINDS) and min(injected.values()) >= 40
        rejects = app.decoder.rejects
        for kind, sent in injected.items():
            # Every one this socket read was refused as its kind (none got lost on localhost).
            assert rejects[ATTACK_REJECT_REASON[kind]] >= sent * 0.9, (kind, sent, rejects)
        # Nothing injected was accepted: the genuine messages, once each, and no more.
        assert sorted(app.accepted) == list(range(100, 120))
        assert set(relay.stats.injected) == {"a"}
    finally:
        relay.close()
        sender.close()

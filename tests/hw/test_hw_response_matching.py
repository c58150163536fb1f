from __future__ import annotations

import asyncio

from aerobridge.hw.client import PayloadClient
from aerobridge.hw.protocol import RESPONSE_BIT, Frame, MsgType


async def test_response_of_another_type_with_the_same_seq_is_not_an_answer() -> None:
    client = PayloadClient(url="loop://")  # never opened: _on_frame is pure bookkeeping
    fut: asyncio.Future[Frame] = asyncio.get_running_loop().create_future()
    client._pending[7] = (MsgType.STATUS, fut)
    client._on_frame(Frame(MsgType.OPEN_SLIDE | RESPONSE_BIT, 7, b"\x00"))  # late, other type
    assert not fut.done()
    client._on_frame(Frame(MsgType.STATUS | RESPONSE_BIT, 7, b"\x00"))
    assert fut.done()

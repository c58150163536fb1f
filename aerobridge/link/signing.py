"""MAVLink 2 signature checks with replay protection (pure: bytes and times in, verdicts out).

Outgoing frames are signed by pymavlink (``MAVLink.signing``) with timestamps from
``SigningState.next_tx_timestamp``. Incoming frames are verified here rather than by pymavlink's
``check_signature`` because that one records a stream's timestamp *before* comparing the
signature: one forged frame with a huge timestamp would make every genuine frame of that stream
look like a replay. Here the signature is checked first, then the timestamp must increase per
stream (link_id, system id, component id), and a stream we have not seen may start at most
``new_stream_window`` behind our clock, which with persisted timestamps defeats replays across a
restart.

One deliberate extension of the MAVLink rule ("greater than the last"): a frame up to
``reorder_window`` older than the stream's newest is accepted if its exact timestamp has not been
seen (an anti-replay window, as in IPsec). A radio link or a router can reorder datagrams; the
strict rule would turn every reordering into a loss. ``reorder_window_s=0`` is the strict rule.
"""

from __future__ import annotations

import hashlib
import hmac
from collections import deque

from aerobridge.link.keys import SigningTimestamps, StreamKey

# MAVLink 2 signing timestamps count 10 us since 2015-01-01T00:00:00Z.
SIGNING_EPOCH_UNIX_S = 1_420_070_400
TICKS_PER_S = 100_000
SIGNATURE_LEN = 13  # link_id u8, timestamp u48, signature 6 bytes
IFLAG_SIGNED = 0x01
MAGIC_V2 = 0xFD
# Restart margin: timestamps we may have sent after the last save.
RESTART_MARGIN_TICKS = 10 * TICKS_PER_S
_MAX_RECENT = 4096


def unix_to_ticks(t_unix_s: float) -> int:
    return max(0, int((t_unix_s - SIGNING_EPOCH_UNIX_S) * TICKS_PER_S))


def frame_signature(key: bytes, frame_without_sig: bytes) -> bytes:
    """The 6-byte MAVLink 2 signature: sha256(key + header..timestamp)[:6]."""
    return hashlib.sha256(key + frame_without_sig).digest()[:6]


class SigningState:
    """One fleet key, our outgoing timestamp and each incoming stream's last timestamp."""

    def __init__(
        self,
        key: bytes,
        link_id: int = 0,
        new_stream_window_s: float = 60.0,
        restored: SigningTimestamps | None = None,
        reorder_window_s: float = 0.5,
    ) -> None:
        self.key = key
        self.link_id = link_id
        self.new_stream_window_ticks = int(new_stream_window_s * TICKS_PER_S)
        restored = restored or SigningTimestamps()
        self._tx = restored.tx + RESTART_MARGIN_TICKS if restored.tx else 0
        self._streams: dict[StreamKey, int] = dict(restored.streams)
        self.reorder_window_ticks = int(reorder_window_s * TICKS_PER_S)
        # Per stream: timestamps accepted inside the window, as a set (lookup) and in arrival
        # order (pruning from the oldest, O(1) per frame).
        self._recent: dict[StreamKey, tuple[set[int], deque[int]]] = {}
        # Restored streams: we no longer know which timestamps near the newest were seen.
        self._floor: dict[StreamKey, int] = dict(restored.streams)

    def __repr__(self) -> str:  # never show the key
        return f"SigningState(link_id={self.link_id}, streams={len(self._streams)})"

    def next_tx_timestamp(self, now_unix_s: float) -> int:
        """A timestamp strictly above every one sent (or accepted) so far, and >= the clock."""
        self._tx = max(self._tx + 1, unix_to_ticks(now_unix_s))
        return self._tx

    def snapshot(self) -> SigningTimestamps:
        return SigningTimestamps(tx=self._tx, streams=dict(self._streams))

    def verify(self, frame: bytes, now_unix_s: float) -> str | None:
        """None if ``frame`` (a whole MAVLink 2 frame) is signed, authentic and fresh; else why not.

        Reasons: ``mavlink1``, ``unsigned``, ``truncated``, ``bad_signature``, ``replay``,
        ``stale``, ``future`` (more than ``new_stream_window_s`` ahead of our clock). Only an accepted frame changes any state.
        """
        if not frame or frame[0] != MAGIC_V2:
            return "mavlink1"
        if len(frame) < 3 or not frame[2] & IFLAG_SIGNED:
            return "unsigned"
        if len(frame) < 10 + 2 + SIGNATURE_LEN:
            return "truncated"
        expected = frame_signature(self.key, bytes(frame[:-6]))
        if not hmac.compare_digest(expected, bytes(frame[-6:])):
            return "bad_signature"
        link_id = frame[-13]
        timestamp = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, frame[5], frame[6])
        now_ticks = unix_to_ticks(now_unix_s)
        # Bounded ahead as well as behind: an accepted far-future timestamp would pin its stream
        # (every later genuine frame a "replay") and, through the local timestamp, make every
        # new peer with a correct clock look stale.
        if timestamp > now_ticks + self.new_stream_window_ticks:
            return "future"
        last = self._streams.get(stream)
        recent, order = self._recent.get(stream) or (set(), deque())
        if last is not None:
            if timestamp <= last and (
                timestamp in recent
                or timestamp <= last - self.reorder_window_ticks
                or timestamp <= self._floor.get(stream, -1)
            ):
                return "replay"
        elif timestamp + self.new_stream_window_ticks < now_ticks:
            # Against our own clock, not the local timestamp that peers' frames advance.
            return "stale"
        newest = timestamp if last is None else max(last, timestamp)
        self._streams[stream] = newest
        if self.reorder_window_ticks > 0:
            floor = newest - self.reorder_window_ticks
            recent.add(timestamp)
            order.append(timestamp)
            while order and (order[0] <= floor or len(order) > _MAX_RECENT):
                recent.discard(order.popleft())
            self._recent[stream] = (recent, order)
        self._tx = max(self._tx, timestamp)
        return None

"""MAVLink 2 framing of link payloads in TUNNEL messages (pure: bytes in, verified frames out).

``FrameEncoder`` wraps a codec payload in a signed TUNNEL frame; ``FrameDecoder`` turns received
bytes into ``TunnelFrame``s that passed every check, and counts everything else by reason:

- ``malformed``: not a MAVLink frame (bad CRC, bad length, garbage)
- ``foreign``: a valid MAVLink frame that is not ours (other message, other payload_type);
  normal on a shared radio, ignored
- ``mavlink1`` / ``unsigned`` / ``truncated`` / ``bad_signature`` / ``replay`` / ``stale``:
  signing checks (see ``signing``)
- ``unknown_system``: authentic but from a system id outside the fleet
- ``not_for_us``: addressed to another system; ``own_echo``: our own frame (broadcast)
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from aerobridge.link.signing import SigningState

TUNNEL_PAYLOAD_MAX = 128


@dataclass(frozen=True)
class TunnelFrame:
    """A verified TUNNEL frame addressed to us (or to everyone)."""

    sysid: int
    compid: int
    seq: int  # MAVLink sequence number (per sender, mod 256): used for loss estimates
    target_system: int
    payload: bytes


class FrameEncoder:
    """Builds signed TUNNEL frames from this system's id."""

    def __init__(
        self, system_id: int, component_id: int, payload_type: int, signing: SigningState | None
    ) -> None:
        self._mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._signing = signing
        self._payload_type = payload_type
        if signing is not None:
            self._mav.signing.secret_key = signing.key
            self._mav.signing.link_id = signing.link_id
            self._mav.signing.sign_outgoing = True

    @property
    def system_id(self) -> int:
        return int(self._mav.srcSystem)

    def encode(self, payload: bytes, target_system: int, now_unix_s: float) -> bytes:
        if len(payload) > TUNNEL_PAYLOAD_MAX:
            raise ValueError(f"payload of {len(payload)} bytes exceeds {TUNNEL_PAYLOAD_MAX}")
        if self._signing is not None:
            self._mav.signing.timestamp = self._signing.next_tx_timestamp(now_unix_s)
        msg = mavlink2.MAVLink_tunnel_message(
            target_system,
            0,
            self._payload_type,
            len(payload),
            list(payload.ljust(TUNNEL_PAYLOAD_MAX, b"\0")),
        )
        frame = bytes(msg.pack(self._mav))
        self._mav.seq = (self._mav.seq + 1) % 256
        return frame


class FrameDecoder:
    """Parses a byte stream (serial) or datagrams (UDP) into verified ``TunnelFrame``s.

    ``own_system_id`` None: a passive monitor, which accepts frames addressed to anyone.
    """

    def __init__(
        self,
        own_system_id: int | None,
        fleet: Iterable[int],
        payload_type: int,
        signing: SigningState | None,
    ) -> None:
        self.own_system_id = own_system_id
        self.fleet = frozenset(fleet)
        self.payload_type = payload_type
        self.signing = signing
        self.rejects: Counter[str] = Counter()
        self.accepted = 0
        self._parser = self._new_parser()

    @staticmethod
    def _new_parser() -> mavlink2.MAVLink:
        # No secret key here: pymavlink only parses and checks the CRC; signing.verify decides.
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        return parser

    def reset(self) -> None:
        """Forget a partial frame (each UDP datagram starts afresh, so none can be spliced)."""
        self._parser = self._new_parser()

    def feed_datagram(self, data: bytes, now_unix_s: float) -> list[TunnelFrame]:
        self.reset()
        frames = self.feed(data, now_unix_s)
        if self._parser.buf_len() > 0:
            self.rejects["malformed"] += 1
        self.reset()
        return frames

    def feed(self, data: bytes, now_unix_s: float) -> list[TunnelFrame]:
        try:
            messages = self._parser.parse_buffer(data) or []
        except Exception:
            # pymavlink raises assorted errors on hostile input; none may escape the decoder.
            self.rejects["malformed"] += 1
            self.reset()
            return []
        out: list[TunnelFrame] = []
        for msg in messages:
            frame = self._check(msg, now_unix_s)
            if frame is not None:
                self.accepted += 1
                out.append(frame)
        return out

    def _check(self, msg: mavlink2.MAVLink_message, now_unix_s: float) -> TunnelFrame | None:
        if isinstance(msg, mavlink2.MAVLink_bad_data):
            self.rejects["malformed"] += 1
            return None
        if (
            not isinstance(msg, mavlink2.MAVLink_tunnel_message)
            or msg.payload_type != self.payload_type
        ):
            self.rejects["foreign"] += 1
            return None
        sysid = int(msg.get_srcSystem())
        if sysid == self.own_system_id:
            self.rejects["own_echo"] += 1  # our own broadcast coming back
            return None
        if self.signing is not None:
            reason = self.signing.verify(bytes(msg.get_msgbuf()), now_unix_s)
            if reason is not None:
                self.rejects[reason] += 1
                return None
        if sysid not in self.fleet:
            self.rejects["unknown_system"] += 1
            return None
        if self.own_system_id is not None and msg.target_system not in (0, self.own_system_id):
            self.rejects["not_for_us"] += 1
            return None
        if not 0 <= msg.payload_length <= TUNNEL_PAYLOAD_MAX:
            self.rejects["malformed"] += 1
            return None
        return TunnelFrame(
            sysid=sysid,
            compid=int(msg.get_srcComponent()),
            seq=int(msg.get_seq()),
            target_system=int(msg.target_system),
            payload=bytes(msg.payload[: msg.payload_length]),
        )

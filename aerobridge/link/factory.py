"""Build a signed ``LinkSession`` from the link config (key file, persisted state, transport)."""

from __future__ import annotations

from aerobridge.clock import Clock
from aerobridge.config.link import LinkConfig
from aerobridge.link.keys import TimestampStore, load_key_file
from aerobridge.link.session import LinkSession, WallClock
from aerobridge.link.signing import SigningState
from aerobridge.link.transport import transport_from_url


def build_session(
    cfg: LinkConfig,
    system_id: int,
    clock: Clock | None = None,
    wall: WallClock | None = None,
    seed: int | None = None,
) -> LinkSession:
    """A session (not started) for ``system_id``. Raises KeyFileError, TransportError."""
    key = load_key_file(cfg.key_file, cfg.key_permissions)
    store = TimestampStore(cfg.state_file)
    signing = SigningState(
        key, cfg.signing_link_id, cfg.new_stream_window_s, store.load(), cfg.reorder_window_s
    )
    transport = transport_from_url(cfg.url, cfg.peer_address, cfg.broadcast, cfg.serial_baud)
    return LinkSession.from_config(cfg, system_id, transport, signing, clock, wall, store, seed)

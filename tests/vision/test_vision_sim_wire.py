from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerobridge.vision.sim_wire import (
    HEADER,
    HEADER_SIZE,
    MAGIC,
    Encoding,
    FrameDecoder,
    WireError,
    encode_frame,
)
from aerobridge.vision.types import Frame


def _frame(seq: int, channels: int = 1, h: int = 12, w: int = 17) -> Frame:
    rng = np.random.default_rng(seq)
    shape = (h, w) if channels == 1 else (h, w, channels)
    return Frame(rng.integers(0, 256, shape, dtype=np.uint8), 100.0 + seq / 30, seq)


@pytest.mark.parametrize("channels", [1, 3])
def test_raw_roundtrip_is_exact(channels: int) -> None:
    f = _frame(5, channels)
    out = FrameDecoder().feed(encode_frame(f))
    assert len(out) == 1
    assert out[0].seq == 5 and out[0].t_capture_s == f.t_capture_s
    assert np.array_equal(out[0].image, f.image)


def test_header_layout_is_as_documented() -> None:
    f = _frame(9)
    data = encode_frame(f)
    magic, version, enc, ch, _r, seq, t, w, h, n = HEADER.unpack_from(data)
    assert (magic, version, enc, ch, seq, w, h) == (MAGIC, 1, 0, 1, 9, 17, 12)
    assert t == f.t_capture_s and n == 12 * 17 == len(data) - HEADER_SIZE


def test_jpeg_roundtrip_is_close() -> None:
    img = np.tile(np.linspace(0, 255, 64, dtype=np.uint8), (48, 1))
    f = Frame(img, 1.0, 1)
    out = FrameDecoder().feed(encode_frame(f, Encoding.JPEG, jpeg_quality=95))[0]
    assert out.image.shape == img.shape
    assert np.abs(out.image.astype(int) - img.astype(int)).mean() < 2.0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(min_value=1, max_value=400), min_size=1, max_size=30))
def test_any_chunking_yields_the_same_frames(cuts: list[int]) -> None:
    frames = [_frame(i, 1 + 2 * (i % 2)) for i in range(3)]
    stream = b"".join(encode_frame(f) for f in frames)
    dec = FrameDecoder()
    got: list[Frame] = []
    pos = 0
    for c in cuts:
        got += dec.feed(stream[pos : pos + c])
        pos += c
    got += dec.feed(stream[pos:])
    assert [g.seq for g in got] == [0, 1, 2]
    assert all(np.array_equal(g.image, f.image) for g, f in zip(got, frames, strict=True))
    assert dec.buffered_bytes == 0


def test_bad_magic_is_an_error() -> None:
    data = bytearray(encode_frame(_frame(1)))
    data[0:4] = b"XXXX"
    with pytest.raises(WireError, match="magic"):
        FrameDecoder().feed(bytes(data))


def test_absurd_length_is_an_error_not_a_hang() -> None:
    data = bytearray(encode_frame(_frame(1)))
    HEADER.pack_into(data, 0, MAGIC, 1, 0, 1, 0, 1, 0.0, 17, 12, 2**31)
    with pytest.raises(WireError, match="too large"):
        FrameDecoder().feed(bytes(data))


def test_raw_size_mismatch_and_corrupt_jpeg_are_errors() -> None:
    data = bytearray(encode_frame(_frame(1)))
    HEADER.pack_into(data, 0, MAGIC, 1, 0, 1, 0, 1, 0.0, 16, 12, 12 * 17)
    with pytest.raises(WireError, match="expected"):
        FrameDecoder().feed(bytes(data))
    bad = HEADER.pack(MAGIC, 1, int(Encoding.JPEG), 1, 0, 1, 0.0, 8, 8, 10) + b"notajpeg!!"
    with pytest.raises(WireError, match="JPEG"):
        FrameDecoder().feed(bad)


def test_encode_rejects_bad_images() -> None:
    with pytest.raises(WireError):
        encode_frame(Frame(np.zeros((4, 4), np.float32), 0.0, 0))
    with pytest.raises(WireError):
        encode_frame(Frame(np.zeros((4, 4, 2), np.uint8), 0.0, 0))

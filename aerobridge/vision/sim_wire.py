"""The simulator camera's frame wire format (TCP stream, one frame after another).

Each frame is a fixed 36-byte little-endian header followed by ``payload_len`` bytes:

====== ====== ===========================================================
offset type   field
====== ====== ===========================================================
0      4s     magic ``b"ABFR"``
4      u8     version (1)
5      u8     encoding: 0 raw uint8 pixels (row-major, HxWxC), 1 JPEG
6      u8     channels (1 grey, 3 BGR)
7      u8     reserved (0)
8      u64    seq
16     f64    t_capture_s (sender's monotonic clock; one host, so clocks agree)
24     u32    width
28     u32    height
32     u32    payload_len
====== ====== ===========================================================

Pure bytes in, frames out: no I/O here, so the decoder can be fed any chunking of the stream.
"""

from __future__ import annotations

import struct
from enum import IntEnum

import cv2
import numpy as np

from aerobridge.vision.types import Frame

MAGIC = b"ABFR"
VERSION = 1
HEADER = struct.Struct("<4sBBBBQdIII")
HEADER_SIZE = HEADER.size
# A 4K BGR frame is 25 MB; anything larger is a corrupt length, not a frame.
MAX_PAYLOAD_BYTES = 64 * 1024 * 1024


class Encoding(IntEnum):
    RAW = 0
    JPEG = 1


class WireError(ValueError):
    """The byte stream is not a valid sim_wire frame stream (bad magic, version, sizes, JPEG)."""


def encode_frame(frame: Frame, encoding: Encoding = Encoding.RAW, jpeg_quality: int = 90) -> bytes:
    """One frame as header + payload bytes."""
    image = frame.image
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise WireError(f"image must be uint8 HxW or HxWxC, got {image.dtype} {image.shape}")
    height, width = image.shape[:2]
    channels = 1 if image.ndim == 2 else image.shape[2]
    if channels not in (1, 3):
        raise WireError(f"channels must be 1 or 3, got {channels}")
    if encoding == Encoding.JPEG:
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise WireError("JPEG encoding failed")
        payload = buf.tobytes()
    else:
        payload = np.ascontiguousarray(image).tobytes()
    header = HEADER.pack(
        MAGIC,
        VERSION,
        int(encoding),
        channels,
        0,
        frame.seq,
        float(frame.t_capture_s),
        width,
        height,
        len(payload),
    )
    return header + payload


def _decode_payload(
    encoding: int, channels: int, width: int, height: int, payload: bytes
) -> np.ndarray:
    if encoding == Encoding.RAW:
        expected = width * height * channels
        if len(payload) != expected:
            raise WireError(f"raw payload {len(payload)} bytes, expected {expected}")
        image = np.frombuffer(payload, dtype=np.uint8)
        shape = (height, width) if channels == 1 else (height, width, channels)
        return image.reshape(shape).copy()
    if encoding == Encoding.JPEG:
        flag = cv2.IMREAD_GRAYSCALE if channels == 1 else cv2.IMREAD_COLOR
        decoded = cv2.imdecode(np.frombuffer(payload, dtype=np.uint8), flag)
        if decoded is None:
            raise WireError("corrupt JPEG payload")
        if decoded.shape[:2] != (height, width):
            raise WireError(
                f"JPEG is {decoded.shape[1]}x{decoded.shape[0]}, header {width}x{height}"
            )
        return np.asarray(decoded, dtype=np.uint8)
    raise WireError(f"unknown encoding {encoding}")


class FrameDecoder:
    """Incremental decoder: feed any chunks of the stream, get the complete frames so far.

    After a ``WireError`` the stream is out of sync; the caller should drop the connection.
    """

    def __init__(self) -> None:
        self._buf = bytearray()

    @property
    def buffered_bytes(self) -> int:
        return len(self._buf)

    def feed(self, data: bytes) -> list[Frame]:
        self._buf.extend(data)
        frames: list[Frame] = []
        while len(self._buf) >= HEADER_SIZE:
            (magic, version, encoding, channels, _reserved, seq, t_s, width, height, n) = (
                HEADER.unpack_from(self._buf, 0)
            )
            if magic != MAGIC:
                raise WireError(f"bad magic {bytes(magic)!r}")
            if version != VERSION:
                raise WireError(f"unsupported version {version}")
            if channels not in (1, 3) or width == 0 or height == 0:
                raise WireError(f"bad geometry {width}x{height}x{channels}")
            if n > MAX_PAYLOAD_BYTES:
                raise WireError(f"payload length {n} too large")
            if len(self._buf) < HEADER_SIZE + n:
                break
            payload = bytes(self._buf[HEADER_SIZE : HEADER_SIZE + n])
            del self._buf[: HEADER_SIZE + n]
            image = _decode_payload(encoding, channels, width, height, payload)
            frames.append(Frame(image=image, t_capture_s=t_s, seq=seq))
        return frames

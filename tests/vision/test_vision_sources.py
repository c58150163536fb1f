"""Every camera source against the same expectations (device paths skipped without hardware)."""

from __future__ import annotations

import asyncio
import itertools
import socket
from collections.abc import AsyncIterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from aerobridge.vision.errors import ConnectionLost, ImageError, SourceClosed, SourceError
from aerobridge.vision.sim_wire import encode_frame
from aerobridge.vision.sources import (
    CameraSource,
    FolderSource,
    FrameRecorder,
    OpenCVSource,
    SimCameraSource,
    open_source,
    read_image,
)
from aerobridge.vision.types import Frame

TIMEOUT_S = 20.0


def _img(i: int) -> np.ndarray:
    return np.full((48, 64), 10 + 20 * i, dtype=np.uint8)


async def _read_all(src: CameraSource, n: int | None = None) -> list[Frame]:
    out: list[Frame] = []
    await src.start()
    try:
        while n is None or len(out) < n:
            try:
                out.append(await asyncio.wait_for(src.read(), TIMEOUT_S))
            except SourceClosed:
                break
    finally:
        await src.close()
    return out


async def test_folder_source_reads_images_in_name_order(tmp_path: Path) -> None:
    for i in (2, 0, 1):
        cv2.imwrite(str(tmp_path / f"img_{i:02d}.png"), _img(i))
    (tmp_path / "notes.txt").write_text("not an image")
    frames = await _read_all(open_source(str(tmp_path)))
    assert [int(f.image[0, 0]) for f in frames] == [10, 30, 50]
    assert [f.seq for f in frames] == [1, 2, 3]
    assert all(b.t_capture_s >= a.t_capture_s for a, b in itertools.pairwise(frames))


async def test_recording_replays_with_its_timestamps(tmp_path: Path) -> None:
    rec = FrameRecorder(tmp_path / "rec")
    sent = [Frame(_img(i), 1000.0 + i / 30, 7 + i) for i in range(4)]
    for f in sent:
        rec.write(f)
    rec.close()
    got = await _read_all(open_source(str(tmp_path / "rec")))
    assert [(f.seq, f.t_capture_s) for f in got] == [(f.seq, f.t_capture_s) for f in sent]
    assert all(np.array_equal(a.image, b.image) for a, b in zip(got, sent, strict=True))


async def test_folder_source_corrupt_and_empty(tmp_path: Path) -> None:
    (tmp_path / "a.png").write_bytes(b"not a png")
    src = FolderSource(tmp_path)
    await src.start()
    with pytest.raises(ImageError, match=r"a\.png"):
        await src.read()
    await src.close()
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SourceError, match="no images"):
        await FolderSource(empty).start()


async def test_video_file_source(tmp_path: Path) -> None:
    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 10, (64, 48))
    if not w.isOpened():
        pytest.skip("no MJPG writer in this OpenCV build")
    for i in range(5):
        w.write(cv2.cvtColor(_img(i), cv2.COLOR_GRAY2BGR))
    w.release()
    frames = await _read_all(open_source(str(path)))
    assert len(frames) == 5 and frames[0].image.shape == (48, 64, 3)
    assert [f.seq for f in frames] == [1, 2, 3, 4, 5]
    assert abs(int(frames[4].image[0, 0, 0]) - 90) < 8


async def test_unopenable_capture_is_a_clear_error() -> None:
    with pytest.raises(SourceError, match="cannot open"):
        await OpenCVSource("/nonexistent/video.mp4").start()


@pytest.mark.skipif(not Path("/dev/video0").exists(), reason="no camera device")
async def test_v4l2_device_source() -> None:
    frames = await _read_all(open_source("/dev/video0"), n=3)
    assert len(frames) == 3


def test_open_source_dispatch(tmp_path: Path) -> None:
    assert isinstance(open_source("sim://127.0.0.1:5601"), SimCameraSource)
    assert isinstance(open_source("/dev/video3"), OpenCVSource)
    assert isinstance(open_source("videotestsrc ! appsink"), OpenCVSource)
    assert isinstance(open_source(str(tmp_path)), FolderSource)
    for bad in ("sim://nohost", "sim://:12", "/no/such/thing"):
        with pytest.raises(SourceError):
            open_source(bad)


def test_read_image_errors(tmp_path: Path) -> None:
    with pytest.raises(ImageError, match="no such"):
        read_image(tmp_path / "x.png")
    (tmp_path / "e.png").write_bytes(b"")
    with pytest.raises(ImageError, match="empty"):
        read_image(tmp_path / "e.png")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class FakeCameraServer:
    """The simulator camera server's behaviour: send frames to each client, then hang up."""

    def __init__(self, frames_per_client: int, hang_up: bool = True) -> None:
        self.frames_per_client = frames_per_client
        self.hang_up = hang_up
        self.clients = 0
        self.server: asyncio.base_events.Server | None = None
        self.port = 0

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.clients += 1
        base = 100 * self.clients
        for i in range(self.frames_per_client):
            data = encode_frame(Frame(_img(i), 50.0 + i, base + i))
            # Split writes so the client has to reassemble frames.
            writer.write(data[:50])
            await writer.drain()
            writer.write(data[50:])
            await writer.drain()
        if self.hang_up:
            writer.close()
        else:
            await reader.read()  # hold the connection open, silent

    async def __aenter__(self) -> FakeCameraServer:
        self.server = await asyncio.start_server(self._client, "127.0.0.1", 0)
        self.port = self.server.sockets[0].getsockname()[1]
        return self

    async def __aexit__(self, *exc: object) -> None:
        assert self.server is not None
        self.server.close()


@pytest.fixture
async def server() -> AsyncIterator[FakeCameraServer]:
    async with FakeCameraServer(frames_per_client=3) as s:
        yield s


async def test_sim_source_reads_frames_and_reports_loss_then_reconnects(
    server: FakeCameraServer,
) -> None:
    src = open_source(f"sim://127.0.0.1:{server.port}")
    await src.start()
    got = [await asyncio.wait_for(src.read(), TIMEOUT_S) for _ in range(3)]
    assert [f.seq for f in got] == [100, 101, 102]
    assert [f.t_capture_s for f in got] == [50.0, 51.0, 52.0]
    with pytest.raises(ConnectionLost, match="closed"):
        await asyncio.wait_for(src.read(), TIMEOUT_S)
    # Next read reconnects.
    f = await asyncio.wait_for(src.read(), TIMEOUT_S)
    assert f.seq == 200
    await src.close()
    with pytest.raises(SourceClosed):
        await src.read()


async def test_sim_source_without_reconnect_and_silent_server() -> None:
    async with FakeCameraServer(frames_per_client=1, hang_up=False) as s:
        src = SimCameraSource("127.0.0.1", s.port, reconnect=False, read_timeout_s=0.3)
        await src.start()
        assert (await asyncio.wait_for(src.read(), TIMEOUT_S)).seq == 100
        # A silent server is a timeout error, not a hang.
        with pytest.raises(ConnectionLost, match="no data"):
            await asyncio.wait_for(src.read(), TIMEOUT_S)
        with pytest.raises(ConnectionLost, match="lost"):
            await src.read()
        await src.close()


async def test_sim_source_connection_refused() -> None:
    src = SimCameraSource("127.0.0.1", _free_port(), connect_timeout_s=5.0)
    with pytest.raises(ConnectionLost, match="cannot connect"):
        await src.start()

"""Channels over the real transports: Unix socket + memfd (same host) and TCP loopback.

Integration tests: short temporary socket path, port 0, readiness from return values.
"""

from __future__ import annotations

import asyncio
import gc
import os
import shutil
import tempfile
from collections.abc import Iterator

import numpy as np
import pytest

from rpv_async import HandshakeError, TransportError
from rpv_async.channel import Endpoint, FrameMeta

pytestmark = pytest.mark.timeout(20)

SHAPE = (240, 320, 2)


@pytest.fixture
def short_dir() -> Iterator[str]:
    d = tempfile.mkdtemp(prefix="rpvc", dir="/tmp")
    yield d
    shutil.rmtree(d, ignore_errors=True)


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.mark.parametrize("via", ["unix", "tcp"])
async def test_frames_over_real_sockets_and_nothing_left_behind(via: str, short_dir: str) -> None:
    gc.collect()
    shm_before = set(os.listdir("/dev/shm"))
    fds_before = _open_fds()
    await _transfer(via, short_dir)
    # A mapping (and mmap's fd for it) lives while arrays reference it: collect them first.
    gc.collect()
    assert _open_fds() == fds_before, "an fd (memfd or socket) leaked"
    # Nothing named ever appears in /dev/shm: the pools are memfds.
    assert set(os.listdir("/dev/shm")) == shm_before
    if via == "unix":
        assert not os.path.exists(os.path.join(short_dir, "1.sock"))


async def _transfer(via: str, short_dir: str) -> None:
    prod = Endpoint(cluster="c", pc=1, secret=b"s")
    out = prod.add_output("out", SHAPE, "uint8", buffers=3)
    cons = Endpoint(cluster="c", pc=2, secret=b"s")
    want = {"output": "out", "input": "in", "shape": SHAPE, "dtype": "uint8"}
    if via == "unix":
        path = await prod.listen_unix(os.path.join(short_dir, "1.sock"))
        link = await cons.connect_unix(path, **want)
        assert link.mode == "shm"
    else:
        host, port = await prod.listen_tcp("127.0.0.1", 0)
        assert port > 0
        link = await cons.connect_tcp(host, port, **want)
        assert link.mode == "copy"
    assert link.input is not None
    rng = np.random.default_rng(5)
    sent = [rng.integers(0, 255, SHAPE, dtype=np.uint8) for _ in range(4)]

    async def produce() -> None:
        for t in range(40):
            slot = await out.acquire()
            slot.array[...] = sent[t % 4]
            out.publish(slot, FrameMeta(t, capture_ts=float(t)))

    async def consume() -> None:
        assert link.input is not None
        for t in range(40):
            frame = await link.input.receive()
            assert frame.frame == t
            np.testing.assert_array_equal(frame.array, sent[t % 4])
            frame.release()

    await asyncio.gather(produce(), consume())
    await cons.aclose()
    await prod.aclose()


async def test_wrong_secret_over_tcp_is_refused_and_the_listener_keeps_serving() -> None:
    prod = Endpoint(cluster="c", pc=1, secret=b"s")
    out = prod.add_output("out", (4,), "uint8", buffers=2)
    host, port = await prod.listen_tcp("127.0.0.1", 0)
    intruder = Endpoint(cluster="c", pc=7, secret=b"guess")
    with pytest.raises(HandshakeError):
        await intruder.connect_tcp(host, port, output="out", shape=(4,), dtype="uint8")
    good = Endpoint(cluster="c", pc=2, secret=b"s")
    link = await good.connect_tcp(host, port, output="out", shape=(4,), dtype="uint8")
    slot = await out.acquire()
    slot.array[:] = [1, 2, 3, 4]
    out.publish(slot, FrameMeta(0))
    assert link.input is not None
    frame = await link.input.receive()
    assert frame.array.tolist() == [1, 2, 3, 4]
    frame.release()
    await good.aclose()
    await intruder.aclose()
    await prod.aclose()


_PRODUCER = """
import asyncio, sys
from rpv_async.channel import Endpoint, FrameMeta

async def main():
    ep = Endpoint(cluster="c", pc=1, secret=b"s")
    out = ep.add_output("out", (64,), "uint8", buffers=2)
    print(await ep.listen_unix(sys.argv[1]), flush=True)
    await out.wait_subscribers(1)
    slot = await out.acquire()
    slot.array[:] = 42
    out.publish(slot, FrameMeta(0))
    await asyncio.Event().wait()  # until killed

asyncio.run(main())
"""


async def test_sigkilled_producer_leaves_no_segment_and_the_consumer_sees_the_close(
        short_dir: str) -> None:
    import signal
    import subprocess
    import sys

    shm_before = set(os.listdir("/dev/shm"))
    proc = subprocess.Popen([sys.executable, "-c", _PRODUCER, os.path.join(short_dir, "p")],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        path = (await asyncio.to_thread(proc.stdout.readline)).strip()  # readiness line
        cons = Endpoint(cluster="c", pc=2, secret=b"s")
        link = await cons.connect_unix(path, output="out", shape=(64,), dtype="uint8")
        assert link.input is not None
        frame = await link.input.receive()
        os.kill(proc.pid, signal.SIGKILL)
        await asyncio.to_thread(proc.wait)
        with pytest.raises(TransportError, match="closed"):
            await asyncio.wait_for(link.input.receive(), 5)
        # The memfd outlives its creator only through our own mapping; nothing is named.
        assert int(frame.array.sum()) == 42 * 64
        frame.release()  # a no-op now: the link is gone
        assert set(os.listdir("/dev/shm")) == shm_before
        await cons.aclose()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

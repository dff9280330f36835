"""One conformance suite for every transport: Unix socket, TCP (loopback) and in-memory.

The Unix and TCP cases are integration tests: short temporary socket paths, port 0, readiness
from the listener's return value (never a sleep).
"""

from __future__ import annotations

import asyncio
import os
import random
import shutil
import socket
import tempfile
from collections.abc import AsyncIterator, Iterator

import pytest

from rpv_async import TransportError
from rpv_async.testing.memory import memory_pair
from rpv_async.transport import (
    Transport,
    _tcp,
    connect_tcp,
    connect_unix,
    listen_tcp,
    listen_unix,
)
from rpv_async.wire import (
    Control,
    Decoder,
    FrameHeader,
    FrameSpec,
    encode_control,
    encode_frame_header,
)

pytestmark = pytest.mark.timeout(20)


@pytest.fixture
def short_dir() -> Iterator[str]:
    # sun_path is limited to 107 bytes: pytest's tmp_path can be longer.
    d = tempfile.mkdtemp(prefix="rpvt", dir="/tmp")
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture(params=["unix", "tcp", "memory"])
async def pair(request: pytest.FixtureRequest,
               short_dir: str) -> AsyncIterator[tuple[Transport, Transport]]:
    kind = request.param
    accepted: asyncio.Queue[Transport] = asyncio.Queue()
    listener = None
    if kind == "unix":
        listener = await listen_unix(os.path.join(short_dir, "s"), accepted.put_nowait)
        client: Transport = await connect_unix(listener.address)
        server = await accepted.get()
    elif kind == "tcp":
        tcp = await listen_tcp("127.0.0.1", 0, accepted.put_nowait)
        listener = tcp
        client = await connect_tcp(*tcp.address)
        server = await accepted.get()
    else:
        client, server = memory_pair()
    yield client, server
    client.close()
    server.close()
    await client.wait_closed()
    await server.wait_closed()
    if listener is not None:
        listener.close()


async def test_bytes_arrive_in_order_and_intact_both_ways(pair) -> None:
    a, b = pair
    rng = random.Random(7)
    big = rng.randbytes(1_228_800)
    a.send(b"hello ", memoryview(b"world"))
    a.send(big)
    assert await b.receive_exactly(11) == b"hello world"
    assert await b.receive_exactly(len(big)) == big
    b.send(b"pong")
    buf = bytearray(16)
    n = await a.receive_into(buf)
    got = bytes(buf[:n]) + await a.receive_exactly(4 - n)
    assert got == b"pong"
    assert a.bytes_sent == 11 + len(big)


async def test_close_gives_the_peer_end_of_stream(pair) -> None:
    a, b = pair
    a.send(b"last")
    await asyncio.sleep(0)  # let the bytes leave before closing (memory/unix close drops queue)
    a.close()
    assert await b.receive_exactly(4) == b"last"
    assert await b.receive() == b""
    await asyncio.wait_for(b.wait_closed(), 5)
    with pytest.raises(TransportError, match="closed"):
        a.send(b"more")


async def test_extra_attributes(pair) -> None:
    a, b = pair
    assert a.extra("kind") == b.extra("kind") in {"unix", "tcp", "memory"}
    assert a.extra("peer") is not None and b.extra("peer") is not None
    assert a.extra("supports_fds") is (a.extra("kind") != "tcp")
    assert a.extra("no-such-thing", "dflt") == "dflt"


async def test_fd_passing_or_a_clear_refusal(pair) -> None:
    a, b = pair
    fd = os.memfd_create("rpv-test", os.MFD_CLOEXEC)
    try:
        os.write(fd, b"shared")
        if not a.supports_fds:
            with pytest.raises(TransportError, match="file descriptors"):
                a.send(b"x", fds=[fd])
            return
        a.send(b"x", fds=[fd])
        assert b.extra("fds") == []  # nothing received before the first pull
        assert await b.receive_exactly(1) == b"x"
        assert len(b.extra("fds")) == 1
        (got,) = await b.take_fds(1)
        try:
            assert got != fd
            assert os.pread(got, 6, 0) == b"shared"  # the same memory object
        finally:
            os.close(got)
    finally:
        os.close(fd)


class _TinyReceiver:
    """Hands out 100-byte buffers: the transport must cope with small receive buffers."""

    def __init__(self, expect: int) -> None:
        self.buf = bytearray(100)
        self.data = bytearray()
        self.expect = expect
        self.complete = asyncio.Event()
        self.done = asyncio.get_running_loop().create_future()

    def get_buffer(self) -> memoryview:
        return memoryview(self.buf)

    def buffer_updated(self, nbytes: int) -> None:
        self.data += self.buf[:nbytes]
        if len(self.data) >= self.expect:
            self.complete.set()

    def fds_received(self, fds: list[int]) -> None:
        for fd in fds:
            os.close(fd)

    def connection_lost(self, exc: BaseException | None) -> None:
        if not self.done.done():
            self.done.set_result(exc)


async def test_push_receiver_gets_everything_through_small_buffers(pair) -> None:
    a, b = pair
    payload = random.Random(1).randbytes(50_000)
    r = _TinyReceiver(len(payload))
    b.start(r)
    a.send(payload)
    await a.drain()
    await asyncio.wait_for(r.complete.wait(), 10)
    assert bytes(r.data) == payload
    a.close()
    assert await asyncio.wait_for(r.done, 5) is None
    with pytest.raises(TransportError, match="already started"):
        b.start(r)


async def test_drain_waits_for_the_peer_and_when_writable_fires(pair) -> None:
    a, b = pair
    a.high_water = 1024
    chunk = bytes(8 << 20) if a.extra("kind") != "memory" else bytes(4096)
    a.send(chunk)
    fired = asyncio.get_running_loop().create_future()
    a.when_writable(lambda: fired.set_result(True) if not fired.done() else None)
    reader = asyncio.ensure_future(b.receive_exactly(len(chunk)))
    await asyncio.wait_for(a.drain(), 10)
    assert a.write_buffer_size() <= 1024
    assert await asyncio.wait_for(fired, 10)
    assert len(await reader) == len(chunk)


async def test_tcp_listener_binds_exactly_and_reports_port() -> None:
    listener = await listen_tcp("127.0.0.1", 0, lambda t: t.close())
    try:
        host, port = listener.address
        assert host == "127.0.0.1" and port > 0
        with pytest.raises(TransportError, match="cannot listen"):
            await listen_tcp("127.0.0.1", port, lambda t: None)
        conn = await connect_tcp(host, port)
        assert conn.extra("peer") == (host, port)
        sock = conn.extra("socket")
        assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY)
        conn.close()
        await conn.wait_closed()
    finally:
        listener.close()
        await listener.wait_closed()
    with pytest.raises(TransportError, match="cannot connect"):
        await connect_tcp("127.0.0.1", port)


async def test_unix_listener_path_rules(short_dir: str) -> None:
    path = os.path.join(short_dir, "n.sock")
    listener = await listen_unix(path, lambda t: t.close())
    assert listener.address == path and os.path.exists(path)
    with pytest.raises(TransportError, match="another process is listening"):
        await listen_unix(path, lambda t: None)
    listener.close()
    assert not os.path.exists(path)
    # A stale socket file (its owner was killed) is replaced.
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(path)
    stale.close()
    listener = await listen_unix(path, lambda t: t.close())
    listener.close()
    with pytest.raises(TransportError, match="too long"):
        await listen_unix("/tmp/" + "x" * 120, lambda t: None)
    with pytest.raises(TransportError, match="cannot connect"):
        await connect_unix(path)


async def test_a_peer_that_starts_reading_after_the_close_still_sees_data_then_eof(pair) -> None:
    a, b = pair
    a.send(b"bye")
    await asyncio.sleep(0)  # let the bytes leave (unix/memory close drops a local queue)
    a.close()
    await a.wait_closed()
    assert await b.receive_exactly(3) == b"bye"
    assert await b.receive() == b""


async def test_close_flushes_what_is_queued_and_abort_does_not(pair) -> None:
    a, b = pair
    big = random.Random(2).randbytes(4 << 20)  # more than the socket buffers take at once
    a.send(big)
    a.close()
    with pytest.raises(TransportError):
        a.send(b"late")
    assert await b.receive_exactly(len(big)) == big
    assert await b.receive() == b""
    b.abort()
    await asyncio.wait_for(b.wait_closed(), 5)
    assert b.closed


# -- TCP reception policy: SO_RCVLOWAT and one payload per loop iteration -------------------


class _FakeSock:
    def __init__(self) -> None:
        self.lowat: list[int] = []

    def setsockopt(self, level: int, opt: int, value: int) -> None:
        if (level, opt) == (socket.SOL_SOCKET, socket.SO_RCVLOWAT):
            self.lowat.append(value)


class _FakeLoopTransport:
    """What the TCP transport needs of an asyncio transport: no socket, every call seen."""

    def __init__(self) -> None:
        self.sock = _FakeSock()
        self.calls: list[str] = []

    def get_extra_info(self, name: str, default: object = None) -> object:
        return self.sock if name == "socket" else default

    def pause_reading(self) -> None:
        self.calls.append("pause")

    def resume_reading(self) -> None:
        self.calls.append("resume")

    def set_write_buffer_limits(self, high: int | None = None) -> None:
        pass

    def is_closing(self) -> bool:
        return False

    def abort(self) -> None:
        self.calls.append("abort")


class _DecoderReceiver:
    """Like the channel Link: a wire Decoder behind the Receiver interface."""

    def __init__(self, decoder: Decoder) -> None:
        self.decoder = decoder
        self.events: list[object] = []

    def get_buffer(self) -> memoryview:
        return self.decoder.get_buffer()

    def buffer_updated(self, nbytes: int) -> None:
        self.events.extend(self.decoder.buffer_updated(nbytes))

    def pending_bytes(self) -> int:
        return self.decoder.pending_bytes()

    def fds_received(self, fds: list[int]) -> None:
        pass

    def connection_lost(self, exc: BaseException | None) -> None:
        pass


def _tcp_with_decoder(nbytes: int) -> tuple[_tcp._Protocol, _FakeLoopTransport, _DecoderReceiver]:
    loop_t = _FakeLoopTransport()
    proto = _tcp._Protocol()
    proto.connection_made(loop_t)  # type: ignore[arg-type]
    d = Decoder(edge="t")
    d.expect = FrameSpec.of((nbytes,), "uint8")
    d.buffers = 2
    rec = _DecoderReceiver(d)
    assert proto.owner is not None
    proto.owner.start(rec)
    loop_t.calls.clear()  # connection_made paused, start resumed
    return proto, loop_t, rec


def _read(proto: _tcp._Protocol, src: memoryview, chunk: int) -> memoryview:
    """One recv as the loop does it: into get_buffer(), at most ``chunk`` bytes."""
    buf = proto.get_buffer(-1)
    n = min(len(buf), len(src), chunk)
    buf[:n] = src[:n]
    proto.buffer_updated(n)
    return src[n:]


async def test_tcp_waits_for_the_rest_of_a_big_payload_then_yields_once_per_frame() -> None:
    nbytes = _tcp.LOWAT_MIN * 2
    proto, loop_t, rec = _tcp_with_decoder(nbytes)
    payload = random.Random(2).randbytes(nbytes)
    head = encode_frame_header(7, 1.0, [], 0, (nbytes,), "|u1", 1, 2.0, nbytes)
    src = memoryview(head + payload + encode_control("after", {}))
    src = _read(proto, src, 1 << 20)  # the header window: header + start of the payload
    first = nbytes - (4096 - len(head))
    assert loop_t.sock.lowat == [first]  # readable only once the rest is queued
    src = _read(proto, src, 300_000)  # a short read: the wait shrinks with what is left
    assert loop_t.sock.lowat == [first, first - 300_000]
    assert loop_t.calls == []
    src = _read(proto, src, 1 << 30)  # the rest: exactly to the frame boundary
    (frame,) = rec.events
    assert isinstance(frame, FrameHeader) and bytes(frame.payload or b"") == payload
    assert loop_t.sock.lowat[-1] == 1  # a small message after it is not held back
    assert loop_t.calls == ["pause"]  # the consumer runs before the next frame is read
    await asyncio.sleep(0)
    assert loop_t.calls == ["pause", "resume"]
    src = _read(proto, src, 1 << 20)
    assert not len(src) and isinstance(rec.events[-1], Control)
    assert loop_t.calls == ["pause", "resume"] and loop_t.sock.lowat[-1] == 1


async def test_tcp_small_payloads_are_read_without_waiting_or_yielding() -> None:
    nbytes = 150_000  # below LOWAT_MIN: read as it comes (copies overlap the sender's)
    proto, loop_t, rec = _tcp_with_decoder(nbytes)
    head = encode_frame_header(1, 1.0, [], 0, (nbytes,), "|u1", 0, 2.0, nbytes)
    src = memoryview(head + bytes(nbytes))
    while len(src):
        src = _read(proto, src, 65536)
    assert len(rec.events) == 1 and loop_t.sock.lowat == []
    assert loop_t.calls == ["pause"]  # still one payload per iteration: it took 3 reads


async def test_tcp_protocol_error_from_the_receiver_aborts_only_that_connection() -> None:
    proto, loop_t, rec = _tcp_with_decoder(16)
    src = memoryview(b"XX" + bytes(40))
    _read(proto, src, 1 << 20)
    assert loop_t.calls == ["abort"]
    assert proto.owner is not None and proto.owner.is_closing()


async def test_tcp_big_frames_then_a_small_message_over_loopback() -> None:
    # Real sockets: frames bigger than LOWAT_MIN, each followed by a CONTROL message that
    # must arrive without waiting for more data (SO_RCVLOWAT is reset after each payload).
    from rpv_async.channel import Endpoint, FrameMeta, LinkHandler

    shape = (_tcp.LOWAT_MIN + 4096,)
    got: asyncio.Queue[str] = asyncio.Queue()

    class _H(LinkHandler):
        def on_control(self, link: object, kind: str, data: dict[str, object]) -> None:
            got.put_nowait(kind)

    prod = Endpoint(cluster="c", pc=1, secret=b"s")
    out = prod.add_output("out", shape, "uint8", buffers=2)
    host, port = await prod.listen_tcp("127.0.0.1", 0)
    cons = Endpoint(cluster="c", pc=2, secret=b"s", handler=_H())
    link = await cons.connect_tcp(host, port, output="out", input="in", shape=shape,
                                  dtype="uint8")
    assert link.input is not None
    rng = random.Random(4)
    for t in range(3):
        data = rng.randbytes(shape[0])
        slot = await out.acquire()
        slot.array[:] = memoryview(data)
        out.publish(slot, FrameMeta(t))
        (server_link,) = out.subscribers
        server_link.send_control(f"after{t}")
        frame = await asyncio.wait_for(link.input.receive(), 5)
        assert frame.frame == t and frame.array.tobytes() == data
        frame.release()
        assert await asyncio.wait_for(got.get(), 5) == f"after{t}"
        sock = link.transport.extra("socket")
        assert sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVLOWAT) == 1
    await cons.aclose()
    await prod.aclose()

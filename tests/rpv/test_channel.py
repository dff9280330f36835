"""Channels, credits, links and the handshake, over the in-memory network (no sockets).

``fd_passing=True`` exercises the same-host path (memfd passed, descriptors on the wire,
read-only views of the producer's buffer); ``False`` the TCP path (payload copied into the
consumer's receive pool).
"""

from __future__ import annotations

import asyncio
import logging
import struct
from collections.abc import AsyncIterator
from typing import Any

import numpy as np
import pytest

from rpv_async import BufferPoolError, FrameMismatchError, HandshakeError, TransportError
from rpv_async.channel import FLAG_INCOMPLETE, Endpoint, FrameMeta, Link, LinkHandler
from rpv_async.testing.memory import MemoryNetwork, memory_pair
from rpv_async.wire import encode_credit, encode_hello

pytestmark = pytest.mark.timeout(10)

SHAPE = (24, 32, 2)
SECRET = b"k3y"


class Recorder(LinkHandler):
    def __init__(self) -> None:
        self.events: list[tuple[Any, ...]] = []
        self.closed: list[tuple[Link, BaseException | None]] = []
        self.changed = asyncio.Event()

    def on_link(self, link: Link) -> None:
        self.events.append(("link", link.peer_pc, link.kind))

    def on_fss(self, link: Link, t: int, due: float) -> None:
        self.events.append(("fss", t, due))
        self.changed.set()

    def on_control(self, link: Link, kind: str, data: dict[str, Any]) -> None:
        self.events.append(("control", kind, data))
        self.changed.set()

    def on_async(self, link: Link, name: str, value: Any, ts: float) -> None:
        self.events.append(("async", name, value))
        self.changed.set()

    def on_closed(self, link: Link, exc: BaseException | None) -> None:
        self.closed.append((link, exc))
        self.changed.set()


@pytest.fixture(params=[True, False], ids=["shm", "copy"])
async def net(request: pytest.FixtureRequest) -> AsyncIterator[MemoryNetwork]:
    yield MemoryNetwork(fd_passing=request.param)


@pytest.fixture
async def producer(net: MemoryNetwork) -> AsyncIterator[Endpoint]:
    ep = Endpoint(cluster="test", pc=1, secret=SECRET, handler=Recorder())
    ep.add_output("out", SHAPE, "uint8", buffers=3)
    net.listen("1", ep)
    yield ep
    await ep.aclose()


async def _consumer(net: MemoryNetwork, pc: int, **kw: Any) -> tuple[Endpoint, Link]:
    ep = Endpoint(cluster=kw.pop("cluster", "test"), pc=pc, secret=kw.pop("secret", SECRET),
                  handler=Recorder())
    want = {"output": "out", "input": "in", "shape": SHAPE, "dtype": "uint8"} | kw
    return ep, await net.connect("1", ep, **want)


async def _publish(out: Any, frames: range, **kw: Any) -> None:
    """Publish frames ``frames`` (contents left as they are) through output ``out``."""
    for t in frames:
        slot = await out.acquire()
        out.publish(slot, FrameMeta(t), **kw)


def _pattern(t: int) -> np.ndarray:
    return (np.arange(np.prod(SHAPE), dtype=np.uint32).reshape(SHAPE) * 7 + t).astype(np.uint8)


async def test_frames_arrive_in_order_intact_and_read_only(net, producer) -> None:
    out = producer.outputs["out"]
    cons, link = await _consumer(net, 2)
    assert link.mode == ("shm" if net.fd_passing else "copy")
    for t in range(10):
        slot = await out.acquire()
        slot.array[...] = _pattern(t)
        out.publish(slot, FrameMeta(t, capture_ts=100.0 + t, hops=[(1, 5.0)],
                                    flags=FLAG_INCOMPLETE if t == 3 else 0))
        frame = await link.input.receive()
        assert frame.meta == FrameMeta(t, 100.0 + t, [(1, 5.0)], FLAG_INCOMPLETE if t == 3 else 0)
        np.testing.assert_array_equal(frame.array, _pattern(t))
        assert not frame.array.flags.writeable
        with pytest.raises(ValueError):
            frame.array[0, 0, 0] = 1
        assert frame.arrival >= frame.sent_ts
        frame.release()
        frame.release()  # idempotent
    stats = link.input.statistics()
    assert stats["frames"] == 10 and stats["bytes"] == 10 * np.prod(SHAPE)
    assert stats["dropped"] == {} and stats["held"] == 0
    await cons.aclose()


async def test_same_host_consumer_reads_the_producers_buffer_in_place() -> None:
    net = MemoryNetwork(fd_passing=True)
    prod = Endpoint(cluster="test", pc=1, secret=SECRET)
    out = prod.add_output("out", SHAPE, "uint8", buffers=2)
    net.listen("1", prod)
    cons, link = await _consumer(net, 2)
    slot = out.try_acquire()
    assert slot is not None
    slot.array[...] = 1
    out.publish(slot, FrameMeta(0))
    frame = await link.input.receive()
    # A write into the send buffer is visible through the consumer's view: no copy was made.
    out.pool.arrays[frame.index][0, 0, 0] = 99
    assert frame.array[0, 0, 0] == 99
    frame.release()
    await cons.aclose()
    await prod.aclose()


async def test_a_slot_is_reused_only_after_every_consumer_released_it(net, producer) -> None:
    out = producer.outputs["out"]
    c2, l2 = await _consumer(net, 2)
    c3, l3 = await _consumer(net, 3, input="other")
    await out.wait_subscribers(2)
    held = []
    for t in range(3):
        slot = out.try_acquire()
        assert slot is not None
        out.publish(slot, FrameMeta(t))
    for link in (l2, l3):
        held.append([await link.input.receive() for _ in range(3)])
    assert out.try_acquire() is None  # all 3 slots held by both consumers
    waiter = asyncio.ensure_future(out.acquire())
    held[0][0].release()  # consumer 2 releases slot of frame 0: consumer 3 still holds it
    for _ in range(5):
        await asyncio.sleep(0)
    assert not waiter.done()
    held[1][0].release()
    slot = await asyncio.wait_for(waiter, 5)
    assert slot.index == held[0][0].index
    assert out.statistics()["credits_outstanding"] == {l2.name: 2, l3.name: 2}
    out.discard(slot)
    with pytest.raises(BufferPoolError):
        out.publish(slot, FrameMeta(9))  # a slot is single-use
    for frames in held:
        for f in frames:
            f.release()
    await c2.aclose()
    await c3.aclose()


async def test_a_vanished_consumer_returns_its_credits(net, producer) -> None:
    out = producer.outputs["out"]
    cons, link = await _consumer(net, 2)
    for t in range(3):
        slot = out.try_acquire()
        assert slot is not None
        out.publish(slot, FrameMeta(t))
    await link.input.receive()  # holds it, never releases
    assert out.try_acquire() is None
    await cons.aclose()
    slot = await asyncio.wait_for(out.acquire(), 5)
    out.discard(slot)
    assert out.statistics()["free"] == 3 and out.statistics()["consumers"] == 0
    # With no consumer a published frame frees its slot at once and is counted.
    slot = await out.acquire()
    assert out.publish(slot, FrameMeta(9)) == 0
    assert out.statistics()["dropped"] == {"no_consumer": 1}


async def test_round_robin_and_latest_policy(net, producer) -> None:
    out = producer.outputs["out"]
    c2, l2 = await _consumer(net, 2)
    c3, l3 = await _consumer(net, 3)
    workers = [lk for lk in producer.links if lk.kind == "frames"]
    for t in range(2):
        slot = await out.acquire()
        out.publish(slot, FrameMeta(t), to=[workers[t % 2]])
    f2, f3 = await l2.input.receive(), await l3.input.receive()
    assert {f2.frame, f3.frame} == {0, 1}
    f2.release()
    f3.release()
    await _publish(out, range(2, 5), to=[workers[0]])
    target = l2.input if workers[0].peer_pc == 2 else l3.input
    assert target is not None
    while len(target) < 3:
        await asyncio.sleep(0)
    latest = target.try_receive_latest()
    assert latest is not None and latest.frame == 4
    assert target.statistics()["dropped"] == {"superseded": 2}
    latest.release()
    await c2.aclose()
    await c3.aclose()


async def test_control_fss_and_async_ride_the_links(net, producer) -> None:
    cons, link = await _consumer(net, 2)
    cons2 = Endpoint(cluster="test", pc=3, secret=SECRET, handler=Recorder())
    clink = await net.connect("1", cons2)  # control only
    assert clink.kind == "control" and clink.name == "1->3"
    server_side = {lk.kind: lk for lk in producer.links if lk.peer_pc == 3}
    server_side["control"].send_fss(7, 123.5)
    server_side["control"].send_control("epoch", {"t0": 1.0})
    for v in range(2):  # async data rides the control link, every value in order
        server_side["control"].send_async("pos", {"v": v}, float(v))
    rec = cons2.handler
    assert isinstance(rec, Recorder)
    while sum(e[0] == "async" for e in rec.events) < 2:
        rec.changed.clear()
        await rec.changed.wait()
    assert ("fss", 7, 123.5) in rec.events and ("control", "epoch", {"t0": 1.0}) in rec.events
    assert [e for e in rec.events if e[0] == "async"] == [("async", "pos", {"v": 0}),
                                                          ("async", "pos", {"v": 1})]
    # upstream direction: a consumer reports to its producer
    link.send_control("done", {"frames": 3})
    prec = producer.handler
    assert isinstance(prec, Recorder)
    while ("control", "done", {"frames": 3}) not in prec.events:
        prec.changed.clear()
        await prec.changed.wait()
    assert ("link", 2, "frames") in prec.events
    await cons.aclose()
    await cons2.aclose()


@pytest.mark.parametrize(
    ("kw", "error", "message"),
    [
        ({"secret": b"wrong"}, HandshakeError, "could not prove the cluster secret"),
        ({"cluster": "other"}, HandshakeError, "wrong cluster 'other'"),
        ({"output": "nope"}, HandshakeError, "has no output 'nope'"),
        ({"shape": (24, 32, 3)}, FrameMismatchError, "expected 24x32x3 uint8, got 24x32x2"),
    ],
)
async def test_bad_peers_are_refused_and_real_peers_keep_working(net, producer, kw, error,
                                                                 message, caplog) -> None:
    good, glink = await _consumer(net, 2)
    caplog.set_level(logging.WARNING)
    bad = None
    with pytest.raises(error, match=message):
        bad, _ = await _consumer(net, 9, **kw)
    assert any("link.refused" in r.message for r in caplog.records)
    out = producer.outputs["out"]
    assert len(out.subscribers) == 1
    slot = await out.acquire()
    out.publish(slot, FrameMeta(1))
    (await glink.input.receive()).release()
    await good.aclose()
    assert bad is None


async def _raw_server_link(producer: Endpoint) -> tuple[Any, asyncio.Future[Link]]:
    client, server = memory_pair()
    link = producer.accept(server)
    return client, link.ready


async def test_wrong_version_and_garbage_are_refused_before_any_frame(producer, caplog) -> None:
    caplog.set_level(logging.WARNING)
    hello = bytearray(encode_hello("test", 5, b"n" * 16, {"kind": "control"}))
    hello[2] = 2  # protocol version 2
    for data, message in [(bytes(hello), "unsupported protocol version 2"),
                          (b"\x16\x03\x01 TLS hello", "bad magic")]:
        client, ready = await _raw_server_link(producer)
        client.send(data)
        with pytest.raises(HandshakeError, match=message):
            await ready
        assert await client.receive() == b""  # the producer hung up
    assert producer.refused == 2 and producer.links == []


async def test_malformed_message_closes_only_that_link(net, producer, caplog) -> None:
    caplog.set_level(logging.WARNING)
    c2, l2 = await _consumer(net, 2)
    c3, l3 = await _consumer(net, 3)
    out = producer.outputs["out"]
    # Consumer 3 returns a credit for a buffer it does not hold, then garbage.
    l3.transport.send(encode_credit(2))
    rec = producer.handler
    assert isinstance(rec, Recorder)
    while not rec.closed:
        rec.changed.clear()
        await rec.changed.wait()
    (closed, exc), = rec.closed
    assert closed.peer_pc == 3 and "does not hold" in str(exc)
    assert any("link.protocol_error" in r.message and "does not hold" in r.message
               for r in caplog.records)
    slot = await out.acquire()
    assert out.publish(slot, FrameMeta(5)) == 1
    frame = await l2.input.receive()
    assert frame.frame == 5
    frame.release()
    with pytest.raises(TransportError):
        await l3.input.receive()
    await c2.aclose()
    await c3.aclose()


async def test_truncated_frame_is_a_logged_protocol_error(caplog) -> None:
    caplog.set_level(logging.WARNING)
    net = MemoryNetwork(fd_passing=False)
    prod = Endpoint(cluster="test", pc=1, secret=SECRET)
    out = prod.add_output("out", SHAPE, "uint8", buffers=2)
    net.listen("1", prod)
    cons, link = await _consumer(net, 2)
    (server_link,) = prod.links
    slot = await out.acquire()
    header = struct.pack("<2sBBII", b"RV", 1, 5, 1, int(np.prod(SHAPE)))
    server_link.transport.send(header[:-1])  # cut short, then the producer dies
    out.discard(slot)
    server_link.transport.close()
    with pytest.raises(TransportError):
        await link.input.receive()
    assert any("closed mid-message" in r.message for r in caplog.records)
    await cons.aclose()
    await prod.aclose()


async def test_statistics_shapes_and_wait_links(net, producer) -> None:
    waiter = asyncio.ensure_future(producer.wait_links(2, role="server"))
    cons, link = await _consumer(net, 2)
    await asyncio.sleep(0)
    assert not waiter.done()
    ctl = await net.connect("1", cons)
    found = await asyncio.wait_for(waiter, 5)
    assert sorted(lk.kind for lk in found) == ["control", "frames"]
    assert [lk.kind for lk in producer.links_to(2)] == ["frames", "control"]
    ctl.close()
    await ctl.wait_closed()
    stats = producer.statistics()
    assert stats["outputs"]["out"]["consumers"] == 1
    assert stats["outputs"]["out"]["shape"] == list(SHAPE)
    while len(producer.links) > 1:
        await asyncio.sleep(0)
    (ls,) = stats["links"][:1]
    assert ls["kind"] == "frames" and ls["state"] == "open"
    assert link.statistics()["input"]["depth"] == 0
    await cons.aclose()


async def test_a_frame_that_disagrees_with_the_edge_closes_that_link(caplog) -> None:
    caplog.set_level(logging.WARNING)
    net = MemoryNetwork()
    prod = Endpoint(cluster="test", pc=1, secret=SECRET)
    prod.add_output("out", SHAPE, "uint8", buffers=2)
    net.listen("1", prod)
    cons, link = await _consumer(net, 2)
    (server_link,) = prod.links
    from rpv_async.wire import FLAG_SHM, encode_frame_header

    server_link.transport.send(
        encode_frame_header(0, 0.0, [], FLAG_SHM, (48, 64, 2), "|u1", 0, 0.0, 0))
    assert link.input is not None
    with pytest.raises(TransportError) as info:
        await link.input.receive()
    assert isinstance(info.value.__cause__, FrameMismatchError)
    assert info.value.__cause__.actual == "48x64x2 uint8"
    assert any("link.protocol_error" in r.message and "expected 24x32x2 uint8, got 48x64x2"
               in r.message for r in caplog.records)
    await cons.aclose()
    await prod.aclose()


async def test_a_silent_peer_is_dropped_after_the_handshake_timeout() -> None:
    prod = Endpoint(cluster="test", pc=1, secret=SECRET, handshake_timeout=0.01)
    client, server = memory_pair()
    link = prod.accept(server)
    with pytest.raises(HandshakeError, match="timed out"):
        await asyncio.wait_for(link.ready, 5)
    assert await client.receive() == b""
    assert prod.refused == 1
    await prod.aclose()


async def test_input_channel_is_an_async_iterator_until_the_link_closes(net, producer) -> None:
    out = producer.outputs["out"]
    cons, link = await _consumer(net, 2)
    await _publish(out, range(3))
    assert link.input is not None
    got = []
    async for frame in link.input:
        got.append(frame.frame)
        frame.release()
        if frame.frame == 2:
            link.close()
    assert got == [0, 1, 2]
    await cons.aclose()


async def test_authorize_refuses_peers_the_plan_does_not_expect() -> None:
    net = MemoryNetwork()
    seen: list[tuple[int, str]] = []

    def authorize(pc: int, want: dict[str, Any]) -> str | None:
        seen.append((pc, want["kind"]))
        return None if pc == 2 else f"PC {pc} is not a consumer of 1.out"

    prod = Endpoint(cluster="test", pc=1, secret=SECRET, authorize=authorize)
    prod.add_output("out", SHAPE, "uint8", buffers=2)
    net.listen("1", prod)
    cons, link = await _consumer(net, 2)
    with pytest.raises(HandshakeError, match="PC 5 is not a consumer of 1.out"):
        await _consumer(net, 5)
    assert seen == [(2, "frames"), (5, "frames")]
    assert [lk.peer_pc for lk in prod.links] == [2]
    await cons.aclose()
    await prod.aclose()


async def test_release_from_a_worker_thread_returns_the_credit(net, producer) -> None:
    out = producer.outputs["out"]
    cons, link = await _consumer(net, 2)
    await _publish(out, range(3))
    assert link.input is not None
    frames = [await link.input.receive() for _ in range(3)]
    assert out.try_acquire() is None
    await asyncio.to_thread(lambda: [f.release() for f in frames])
    slots = [await asyncio.wait_for(out.acquire(), 5) for _ in range(3)]
    assert sorted(s.index for s in slots) == [0, 1, 2]
    for s in slots:
        out.discard(s)
    await cons.aclose()


async def test_callback_delivery_skips_the_queue(net, producer) -> None:
    out = producer.outputs["out"]
    cons, link = await _consumer(net, 2)
    assert link.input is not None
    slot = await out.acquire()
    out.publish(slot, FrameMeta(0))
    while not len(link.input):
        await asyncio.sleep(0)
    got: list[int] = []
    done = asyncio.Event()

    def on_frame(frame) -> None:
        got.append(frame.frame)
        frame.release()
        if frame.frame == 2:
            done.set()
        if frame.frame == 1:
            raise RuntimeError("a buggy DRM callback")  # logged; the frame is released

    link.input.set_callback(on_frame)  # the queued frame 0 is delivered at once
    assert got == [0]
    for t in (1, 2):
        slot = await out.acquire()
        out.publish(slot, FrameMeta(t))
    await asyncio.wait_for(done.wait(), 5)
    assert got == [0, 1, 2] and len(link.input) == 0
    assert link.input.statistics()["held"] == 0
    await cons.aclose()


async def test_closing_wakes_waiters_with_an_error_not_a_cancellation() -> None:
    prod = Endpoint(cluster="test", pc=1, secret=SECRET)
    out = prod.add_output("out", SHAPE, "uint8", buffers=1)
    slot = out.try_acquire()
    assert slot is not None
    acquiring = asyncio.ensure_future(out.acquire())
    subscribing = asyncio.ensure_future(out.wait_subscribers(1))
    linking = asyncio.ensure_future(prod.wait_links(1))
    await asyncio.sleep(0)
    await prod.aclose()
    with pytest.raises(BufferPoolError, match="closed"):
        await acquiring
    with pytest.raises(BufferPoolError, match="closed"):
        await subscribing
    with pytest.raises(TransportError, match="endpoint closed"):
        await linking

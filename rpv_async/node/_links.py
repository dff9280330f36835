"""The node's links to its peers: frame edges with credits, and control links.

This is the node runtime's own data plane over Unix sockets and TCP, built on the sans-I/O
codec and handshake of :mod:`rpv_async.wire`. Frames are received straight into the
consumer's receive buffers (``asyncio.BufferedProtocol`` + ``Decoder.get_buffer``): one copy,
by the kernel, per hop. It offers the node the channel interface of ``docs/ARCHITECTURE.md``
(``OutputPort`` ≈ ``OutputChannel``: ``try_acquire``/``acquire``/``publish``; receive buffers
with ``release()`` returning a credit), so the shared-memory channels of
:mod:`rpv_async.channel` can replace it edge by edge.

Connections (each opens with the HMAC handshake of :mod:`rpv_async.wire._handshake`):

* one **frame edge** per (producer output, consumer input); the consumer dials the producer,
  ``want = {"kind": "frame", "output": name, "input": name}``; FRAME goes down, CREDIT up.
* one **control link** per pair of PCs that talk (FSS, async data, start-up and completion),
  ``want = {"kind": "control"}``; the higher PC dials the lower.

A refused peer (wrong secret, cluster, version, or garbage) is logged and closed; the node
keeps serving the others. A broken link after start-up is reported to ``on_lost``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from rpv_async import wire
from rpv_async._exceptions import HandshakeError, ProtocolError, TransportError
from rpv_async.channel import FrameMeta  # the one frame-metadata type of the runtime
from rpv_async.config import Connection, ConsumerPlan, InputSpec, OutputRef, OutputSpec, Plan

__all__ = ["FrameMeta", "InputEdge", "Links", "OutputPort", "ReceivedFrame", "WriteSlot",
           "control_peers"]

log = logging.getLogger(__name__)

HANDSHAKE_TIMEOUT = 5.0
CONNECT_TIMEOUT = 15.0


def _bytes_view(arr: NDArray[Any]) -> memoryview:
    """A flat byte memoryview of a C-contiguous array (no copy)."""
    return memoryview(arr.reshape(-1).view(np.uint8))  # type: ignore[arg-type]


def control_peers(conn: Connection, plan: Plan, pc: int) -> set[int]:
    """The PCs node ``pc`` keeps a control link with (FSS, async data, start-up, completion):
    the sync PC, FSS and async neighbours, frame neighbours; the sync PC talks to everyone."""
    me = plan.node(pc)
    peers = {conn.cluster.sync} | set(me.fss_from) | set(me.fss_to)
    peers |= set(me.async_predecessors) | set(me.async_successors)
    peers |= set(me.predecessors) | set(me.successors)
    if me.is_sync:
        peers |= set(conn.nodes)
    peers.discard(pc)
    return peers


@dataclass
class WriteSlot:
    """A send buffer of one output: ``array`` is what ``user`` writes and the DSM sends."""

    index: int
    array: NDArray[Any]


class ReceivedFrame:
    """A complete frame in a receive buffer. ``array`` is read-only; ``release()`` returns the
    credit to the producer (idempotent)."""

    __slots__ = ("_release", "arrival", "array", "meta", "source")

    def __init__(self, meta: FrameMeta, array: NDArray[Any], source: OutputRef, arrival: float,
                 release: Callable[[], None]) -> None:
        self.meta = meta
        self.array = array
        self.source = source
        self.arrival = arrival
        self._release: Callable[[], None] | None = release

    def release(self) -> None:
        rel, self._release = self._release, None
        if rel is not None:
            rel()


class OutputPort:
    """The producer end of one sync output, fanning out to its consumers with credits.

    ``buffers`` send buffers; a buffer is free again only when every consumer it was sent to
    has returned its credit (so a frame is written once and never overwritten while held).
    """

    def __init__(self, pc: int, name: str, spec: OutputSpec, consumers: tuple[ConsumerPlan, ...]):
        self.pc = pc
        self.name = name
        self.spec = spec
        self.consumers = consumers
        self.slots = [WriteSlot(i, np.zeros(spec.shape, dtype=spec.dtype))
                      for i in range(spec.buffers)]
        self._free: list[int] = list(range(spec.buffers))
        self._pending: dict[int, set[tuple[int, str]]] = {}
        self._conns: dict[tuple[int, str], _Conn] = {}
        self._waiters: list[asyncio.Future[None]] = []
        self._wire_dtype = np.dtype(spec.dtype).str  # the codec's canonical spelling
        self.sent = 0
        self.waited = 0

    def attach(self, consumer: tuple[int, str], conn: _Conn) -> None:
        self._conns[consumer] = conn

    def try_acquire(self) -> WriteSlot | None:
        """A free send buffer, or ``None`` when consumers hold them all (never blocks)."""
        if not self._free:
            return None
        return self.slots[self._free.pop(0)]

    async def acquire(self) -> WriteSlot:
        """Wait for a free send buffer (backpressure: consumers return credits)."""
        while not self._free:
            self.waited += 1
            fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
            self._waiters.append(fut)
            await fut
        return self.slots[self._free.pop(0)]

    def give_back(self, slot: WriteSlot) -> None:
        """Return an acquired buffer that will not be published."""
        self._free.append(slot.index)
        self._wake()

    def publish(self, slot: WriteSlot, meta: FrameMeta) -> int:
        """Send ``slot`` to every consumer due this frame; returns how many (non-blocking)."""
        sent_ts = time.monotonic()
        hops = [*meta.hops, (self.pc, sent_ts)]
        targets = [c for c in self.consumers if c.gets(meta.frame)]
        pending: set[tuple[int, str]] = set()
        payload = _bytes_view(slot.array) if slot.array.nbytes else b""
        header: bytes | None = None  # the same for every consumer: encoded once, if needed
        for c in targets:
            conn = self._conns.get((c.pc, c.input))
            if conn is None or conn.closed:
                continue
            if header is None:
                header = wire.encode_frame_header(
                    meta.frame, meta.capture_ts, hops, meta.flags, self.spec.shape,
                    self._wire_dtype, slot.index, sent_ts, self.spec.nbytes)
            conn.send(header, payload)
            pending.add((c.pc, c.input))
        if pending:
            self._pending[slot.index] = pending
        else:
            self._free.append(slot.index)
            self._wake()
        self.sent += 1
        return len(pending)

    def credit(self, consumer: tuple[int, str], index: int) -> None:
        waiting = self._pending.get(index)
        if waiting is None:
            return
        waiting.discard(consumer)
        if not waiting:
            del self._pending[index]
            self._free.append(index)
            self._wake()

    def drop_consumer(self, consumer: tuple[int, str]) -> None:
        """A consumer went away: its credits are no longer awaited."""
        self._conns.pop(consumer, None)
        for index in list(self._pending):
            self.credit(consumer, index)

    def _wake(self) -> None:
        while self._waiters and self._free:
            fut = self._waiters.pop(0)
            if not fut.done():
                fut.set_result(None)

    def warm(self) -> None:
        """Touch every slot's pages (page faults now, not on frame 0)."""
        for slot in self.slots:
            slot.array.fill(0)

    def statistics(self) -> dict[str, Any]:
        return {"buffers": len(self.slots), "free": len(self._free),
                "in_flight": len(self._pending), "sent": self.sent,
                "waited_for_credit": self.waited}


class InputEdge:
    """The consumer end of one producer→input edge: a pool of receive buffers.

    The pool holds as many buffers as the producer has send buffers (so a frame the producer
    may send always has a place), and at least the input's own ``buffers``.
    """

    def __init__(self, input_name: str, spec: InputSpec, source: OutputRef, out: OutputSpec,
                 deliver: Callable[[str, ReceivedFrame], None]) -> None:
        self.input_name = input_name
        self.source = source
        self.out = out
        self.name = f"{source}->{input_name}"
        count = max(spec.buffers, out.buffers)
        self.pool = [np.zeros(out.shape, dtype=out.dtype) for _ in range(count)]
        self._free = list(range(count))
        self._deliver = deliver
        self._by_producer_index: dict[int, int] = {}
        self.conn: _Conn | None = None
        self.received = 0
        self.delay = spec.delay if spec.delay is not None and (
            spec.delay.source is None or spec.delay.source == source) else None

    def target(self, header: wire.FrameHeader) -> memoryview:
        if not self._free:
            # Cannot happen while the producer honours credits; a peer that does not is
            # misbehaving: fail this connection, not the node.
            raise ProtocolError(f"FRAME {header.frame} arrived with no free receive buffer "
                                f"(producer ignored credits)", edge=self.name)
        local = self._free.pop(0)
        self._by_producer_index[header.index] = local
        return _bytes_view(self.pool[local]) if self.out.nbytes else memoryview(bytearray(0))

    def frame_arrived(self, header: wire.FrameHeader) -> None:
        local = self._by_producer_index.pop(header.index)
        arr = self.pool[local].view()
        arr.flags.writeable = False
        meta = FrameMeta(header.frame, header.capture_ts, list(header.hops), header.flags)
        released = False

        def release() -> None:
            nonlocal released
            if released:
                return
            released = True
            self._free.append(local)
            if self.conn is not None and not self.conn.closed:
                self.conn.send(wire.encode_credit(header.index))

        self.received += 1
        frame = ReceivedFrame(meta, arr, self.source, time.monotonic(), release)
        if self.delay is not None and header.frame in self.delay.frames:
            # Fault injection: this edge delivers the chosen frames late.
            loop = asyncio.get_running_loop()

            def late() -> None:
                frame.arrival = time.monotonic()
                self._deliver(self.input_name, frame)

            loop.call_later(self.delay.ms / 1000.0, late)
            return
        self._deliver(self.input_name, frame)


class _Conn(asyncio.BufferedProtocol):
    """One connection: handshake, then events routed to the :class:`Links` owner."""

    def __init__(self, links: Links, *, client: bool, peer_pc: int | None,
                 want: dict[str, Any] | None) -> None:
        self.links = links
        self.client = client
        self.peer_pc = peer_pc
        self.want = want or {}
        self.decoder = wire.Decoder(max_header=1 << 20)
        self.decoder.allowed = frozenset(
            {wire.Kind.CHALLENGE, wire.Kind.WELCOME} if client else {wire.Kind.HELLO})
        self.transport: asyncio.Transport | None = None
        self.ready: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self.closed = False
        self._nonce = wire.new_nonce()
        self._peer_nonce = b""
        self.edge: InputEdge | None = None
        self.output: OutputPort | None = None
        self.role = "control"
        self._timer: asyncio.TimerHandle | None = None

    # -- asyncio protocol ---------------------------------------------------------------
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # uvloop's transports implement asyncio.Transport without subclassing it.
        self.transport = cast(asyncio.Transport, transport)
        sock = transport.get_extra_info("socket")
        if sock is not None and sock.family in (socket.AF_INET, socket.AF_INET6):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._timer = asyncio.get_running_loop().call_later(HANDSHAKE_TIMEOUT, self._timeout)
        if self.client:
            self.send(wire.encode_hello(self.links.cluster, self.links.pc, self._nonce,
                                        self.want))

    def get_buffer(self, sizehint: int) -> memoryview:
        return self.decoder.get_buffer()

    def buffer_updated(self, nbytes: int) -> None:
        try:
            events = self.decoder.buffer_updated(nbytes)
            for event in events:
                self._event(event)
        except (ProtocolError, HandshakeError) as exc:
            self._refuse(exc)
        except Exception as exc:  # a bug must close this link, not kill the loop's reader
            log.exception("link.error pc=%s peer_pc=%s", self.links.pc, self.peer_pc)
            self._refuse(ProtocolError(f"{type(exc).__name__}: {exc}"))

    def eof_received(self) -> bool:
        return False

    def connection_lost(self, exc: Exception | None) -> None:
        self.closed = True
        if self._timer is not None:
            self._timer.cancel()
        if not self.ready.done():
            self.ready.set_exception(TransportError(
                "connection closed during the handshake", peer=self.peer_pc))
            self.ready.exception()  # mark retrieved: a refusal is logged, not raised
            return
        self.links.connection_lost(self, exc)

    # -- sending ------------------------------------------------------------------------
    def send(self, *chunks: bytes | memoryview) -> None:
        if self.transport is None or self.closed or self.transport.is_closing():
            return
        self.transport.writelines(chunks)

    def close(self) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.close()

    # -- handshake and routing --------------------------------------------------------
    def _timeout(self) -> None:
        if not self.ready.done():
            self._refuse(HandshakeError("handshake timed out", peer=self.peer_pc))

    def _refuse(self, exc: Exception) -> None:
        peer = self.transport.get_extra_info("peername") if self.transport else None
        level = logging.WARNING if not self.ready.done() else logging.ERROR
        log.log(level, "link.refused pc=%s peer=%r peer_pc=%s reason=%s", self.links.pc,
                peer, self.peer_pc, exc)
        self.links.refused.append(str(exc))
        if not self.ready.done():
            self.ready.set_exception(exc)
            self.ready.exception()
        self.close()

    def _event(self, ev: wire.Event) -> None:
        links = self.links
        if isinstance(ev, wire.Hello):
            if ev.cluster != links.cluster:
                raise HandshakeError(f"wrong cluster {ev.cluster!r} (this is "
                                     f"{links.cluster!r})", peer=ev.pc)
            self.peer_pc = ev.pc
            self._peer_nonce = ev.nonce
            self.want = ev.want
            links.check_want(ev.pc, ev.want)  # raises HandshakeError when unexpected
            mac = wire.server_mac(links.secret, links.cluster, ev.pc, links.pc, ev.nonce,
                                  self._nonce, ev.want)
            self.decoder.allowed = frozenset({wire.Kind.PROOF})
            self.send(wire.encode_challenge(links.cluster, links.pc, self._nonce, mac))
        elif isinstance(ev, wire.Challenge):
            expected = wire.server_mac(links.secret, links.cluster, links.pc, ev.pc,
                                       self._nonce, ev.nonce, self.want)
            if ev.cluster != links.cluster or ev.pc != self.peer_pc or not wire.verify(
                    expected, ev.mac):
                raise HandshakeError("server failed to prove the cluster secret",
                                     peer=self.peer_pc)
            self.send(wire.encode_proof(wire.client_mac(
                links.secret, links.cluster, links.pc, ev.pc, self._nonce, ev.nonce,
                self.want)))
            self._peer_nonce = ev.nonce
        elif isinstance(ev, wire.Proof):
            assert self.peer_pc is not None
            expected = wire.client_mac(links.secret, links.cluster, self.peer_pc, links.pc,
                                       self._peer_nonce, self._nonce, self.want)
            if not wire.verify(expected, ev.mac):
                raise HandshakeError("wrong cluster secret", peer=self.peer_pc)
            self.send(wire.encode_welcome({"pc": links.pc}))
            links.accepted(self)
            self._accepted()
        elif isinstance(ev, wire.Welcome):
            self._accepted()
        elif isinstance(ev, wire.FrameHeader):
            assert self.edge is not None
            self.edge.frame_arrived(ev)
        elif isinstance(ev, wire.Credit):
            assert self.output is not None and self.peer_pc is not None
            self.output.credit((self.peer_pc, str(self.want.get("input"))), ev.index)
        elif isinstance(ev, wire.Fss | wire.AsyncMessage | wire.Control):
            assert self.peer_pc is not None
            links.message(self.peer_pc, ev)

    def _accepted(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        kinds = {wire.Kind.FSS, wire.Kind.ASYNC, wire.Kind.CONTROL}
        if self.want.get("kind") == "frame":
            if self.client:
                assert self.edge is not None
                self.decoder.expect = wire.FrameSpec.of(self.edge.out.shape, self.edge.out.dtype)
                self.decoder.buffers = self.edge.out.buffers
                self.decoder.payload_target = self.edge.target
                self.decoder.edge = self.edge.name
                kinds = {wire.Kind.FRAME}
            else:
                assert self.output is not None
                self.decoder.buffers = len(self.output.slots)
                kinds = {wire.Kind.CREDIT}
        self.decoder.allowed = frozenset(kinds)
        if not self.ready.done():
            self.ready.set_result(None)


MessageHandler = Callable[[int, "wire.Fss | wire.AsyncMessage | wire.Control"], None]


class Links:
    """All connections of one node (see the module docstring).

    ``start()`` listens, dials every peer (retrying until it listens), and returns when every
    expected connection has completed its handshake. ``on_message(pc, event)`` receives FSS,
    ASYNC and CONTROL events; ``on_frame(input, frame)`` complete frames; ``on_lost(pc, why)``
    a link that broke after start-up.
    """

    def __init__(self, conn: Connection, plan: Plan, pc: int, secret: bytes, run_dir: str | None,
                 *, on_message: MessageHandler, on_frame: Callable[[str, ReceivedFrame], None],
                 on_lost: Callable[[int, str], None]) -> None:
        self.conn = conn
        self.plan = plan
        self.pc = pc
        self.cluster = conn.cluster.name
        self.secret = secret
        self.run_dir = run_dir
        self.on_message = on_message
        self.on_lost = on_lost
        self.node = conn.node(pc)
        me = plan.node(pc)
        self.outputs = {name: OutputPort(pc, name, spec, me.outputs[name].consumers)
                        for name, spec in self.node.sync_outputs.items()}
        self.edges: list[InputEdge] = []
        for iname, ispec in self.node.inputs.items():
            for ref in ispec.sources:
                self.edges.append(InputEdge(iname, ispec, ref, conn.output(ref), on_frame))
        self.peers = self._control_peers()
        self.control: dict[int, _Conn] = {}
        self.refused: list[str] = []
        self._servers: list[asyncio.AbstractServer] = []
        self._expected_accepts = self._count_accepts()
        self._accepted = 0
        self._all_accepted: asyncio.Event = asyncio.Event()
        self._sock_path: str | None = None
        self.started = False

    # -- topology -----------------------------------------------------------------------
    def _control_peers(self) -> set[int]:
        return control_peers(self.conn, self.plan, self.pc)

    def _count_accepts(self) -> int:
        frame_consumers = sum(len(p.consumers) for p in self.outputs.values())
        return frame_consumers + sum(1 for p in self.peers if p > self.pc)

    def _address(self, pc: int) -> tuple[str, Any]:
        mine, theirs = self.node, self.conn.node(pc)
        if mine.host == theirs.host and self.run_dir is not None:
            return "unix", os.path.join(self.run_dir, f"{pc}.sock")
        return "tcp", (theirs.host or "127.0.0.1", self.conn.tcp_port(pc))

    def _needs_tcp(self) -> bool:
        related = self.peers | {c.pc for p in self.outputs.values() for c in p.consumers}
        return self.run_dir is None or any(
            self.conn.node(p).host != self.node.host for p in related)

    def check_want(self, peer: int, want: dict[str, Any]) -> None:
        """Server side: is this peer expected to open this connection?"""
        if peer not in self.conn.nodes:
            raise HandshakeError(f"PC {peer} is not in this cluster", peer=peer)
        if want.get("kind") == "control":
            if peer not in self.peers or peer < self.pc:
                raise HandshakeError(f"unexpected control link from PC {peer}", peer=peer)
            return
        if want.get("kind") == "frame":
            port = self.outputs.get(str(want.get("output")))
            if port is None or (peer, want.get("input")) not in {
                    (c.pc, c.input) for c in port.consumers}:
                raise HandshakeError(f"PC {peer} does not consume {self.pc}."
                                     f"{want.get('output')}", peer=peer)
            return
        raise HandshakeError(f"unknown connection kind {want.get('kind')!r}", peer=peer)

    # -- start-up -----------------------------------------------------------------------
    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        if self.run_dir is not None:
            self._sock_path = os.path.join(self.run_dir, f"{self.pc}.sock")
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._sock_path)
            self._servers.append(await loop.create_unix_server(self._server_protocol,
                                                               self._sock_path))
        if self._needs_tcp():
            host = self.node.host or "127.0.0.1"
            self._servers.append(await loop.create_server(
                self._server_protocol, host, self.conn.tcp_port(self.pc), reuse_address=True))
        if self._expected_accepts == 0:
            self._all_accepted.set()
        dials = [self._dial(p, {"kind": "control"}) for p in sorted(self.peers) if p < self.pc]
        for edge in self.edges:
            dials.append(self._dial(edge.source.pc, {"kind": "frame",
                                                     "output": edge.source.output,
                                                     "input": edge.input_name}, edge))
        await asyncio.gather(*dials)
        try:
            async with asyncio.timeout(CONNECT_TIMEOUT):
                await self._all_accepted.wait()
        except TimeoutError:
            raise TransportError(
                f"only {self._accepted} of {self._expected_accepts} peer connections arrived "
                f"within {CONNECT_TIMEOUT:.0f} s (is every node of the cluster running?)"
            ) from None
        self.started = True

    def _server_protocol(self) -> _Conn:
        return _Conn(self, client=False, peer_pc=None, want=None)

    async def _dial(self, pc: int, want: dict[str, Any], edge: InputEdge | None = None) -> None:
        loop = asyncio.get_running_loop()
        kind, addr = self._address(pc)
        deadline = time.monotonic() + CONNECT_TIMEOUT
        while True:
            proto = _Conn(self, client=True, peer_pc=pc, want=want)
            proto.edge = edge
            try:
                if kind == "unix":
                    await loop.create_unix_connection(lambda p=proto: p, addr)  # type: ignore[misc]
                else:
                    await loop.create_connection(lambda p=proto: p, *addr)  # type: ignore[misc]
                await proto.ready
                break
            except (OSError, TransportError) as exc:
                if isinstance(exc, HandshakeError) or time.monotonic() > deadline:
                    raise TransportError(f"cannot connect to PC {pc} at {addr}: {exc}",
                                         peer=pc) from exc
                await asyncio.sleep(0.02)
        if edge is not None:
            edge.conn = proto
        else:
            self.control[pc] = proto

    def accepted(self, conn: _Conn) -> None:
        assert conn.peer_pc is not None
        if conn.want.get("kind") == "frame":
            port = self.outputs[str(conn.want["output"])]
            conn.output = port
            conn.role = "frame"
            port.attach((conn.peer_pc, str(conn.want["input"])), conn)
        else:
            self.control[conn.peer_pc] = conn
        self._accepted += 1
        if self._accepted >= self._expected_accepts:
            self._all_accepted.set()

    @property
    def refused_count(self) -> int:
        """Connections refused so far (wrong secret, cluster, version, garbage)."""
        return len(self.refused)

    async def run_drm(self) -> None:
        """The DRM runs in the protocol callbacks here; this only keeps its place."""
        await asyncio.Event().wait()

    # -- running ------------------------------------------------------------------------
    def message(self, pc: int, ev: wire.Fss | wire.AsyncMessage | wire.Control) -> None:
        self.on_message(pc, ev)

    def connection_lost(self, conn: _Conn, exc: Exception | None) -> None:
        pc = conn.peer_pc if conn.peer_pc is not None else -1
        if conn.output is not None:
            conn.output.drop_consumer((pc, str(conn.want.get("input"))))
        why = f"link to PC {pc} ({conn.want.get('kind')}) lost"
        if exc is not None:
            why += f": {exc}"
        self.on_lost(pc, why)

    def send_fss(self, pc: int, t: int, due: float) -> None:
        link = self.control.get(pc)
        if link is not None:
            link.send(wire.encode_fss(t, due))

    def send_control(self, pc: int, kind: str, data: dict[str, Any] | None = None) -> None:
        link = self.control.get(pc)
        if link is not None:
            link.send(wire.encode_control(kind, data or {}))

    def send_async(self, pc: int, name: str, value: Any, ts: float) -> None:
        link = self.control.get(pc)
        if link is not None:
            link.send(wire.encode_async(name, value, ts))

    async def close(self) -> None:
        for server in self._servers:
            server.close()
        conns = list(self.control.values()) + [e.conn for e in self.edges if e.conn]
        for port in self.outputs.values():
            conns.extend(port._conns.values())
        for c in conns:
            c.close()
        for server in self._servers:
            with contextlib.suppress(Exception):
                await server.wait_closed()
        if self._sock_path is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._sock_path)

    def statistics(self) -> dict[str, Any]:
        return {"outputs": {n: p.statistics() for n, p in self.outputs.items()},
                "inputs": {e.name: {"received": e.received} for e in self.edges},
                "refused": len(self.refused)}

"""The node's links: its data plane and control links, on :mod:`rpv_async.channel`.

One :class:`~rpv_async.channel.Endpoint` per node:

* every sync output is an :class:`~rpv_async.channel.OutputChannel` whose memfd-backed
  slots ARE the arrays ``user`` writes; on one host a consumer reads the producer's slot in
  place (a read-only view) and its ``release()`` returns the credit — zero copies; across
  hosts (TCP) the payload lands in the consumer's own pool;
* every (producer output → consumer input) edge is a frame link opened by the consumer; the
  DRM is one coroutine per edge filing frames for the DPM (with the config's ``delay``
  fault injection);
* FSS, async data and start-up/completion messages ride control links, one per pair of PCs
  that talk (the higher PC dials the lower).

Which transport a link uses is the plan's decision (:meth:`rpv_async.config.Plan.transport`);
this module only carries it out: :attr:`ChannelLinks.transports` maps each kind to how to
listen and how to dial. A new transport is its module in :mod:`rpv_async.transport`, the
plan's rule (:func:`rpv_async.config._plan._transport`) and a row here; the channel layer
takes any transport as it is (``Endpoint.listen`` / ``Endpoint.connect``).

When a peer that will be restarted is lost (``optional`` + ``restart``), :meth:`reconnect`
re-opens, in the background, the links that the restarted peer's start-up waits for.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import os
import time
from collections.abc import Awaitable, Callable
from typing import Any

from rpv_async import transport
from rpv_async._exceptions import HandshakeError, TransportError
from rpv_async.channel import Endpoint, InputChannel, Link, LinkHandler, OutputChannel
from rpv_async.config import Connection, ConsumerPlan, DelaySpec, OutputRef, Plan, TransportKind
from rpv_async.node._linktypes import (
    CONNECT_TIMEOUT,
    FrameMeta,
    ReceivedFrame,
    WriteSlot,
    control_peers,
)

__all__ = ["ChannelLinks"]

log = logging.getLogger(__name__)

ControlHandler = Callable[[int, str, dict[str, Any]], None]
AsyncHandler = Callable[[int, str, Any, float], None]


class _Port:
    """One sync output: the channel plus the node's routing (round robin, hops)."""

    def __init__(self, ep: Endpoint, pc: int, channel: OutputChannel,
                 consumers: tuple[ConsumerPlan, ...]) -> None:
        self.ep = ep
        self.pc = pc
        self.channel = channel
        self.consumers = consumers
        self.broadcast = all(c.modulus <= 1 or c.residue is None for c in consumers)
        self.pairs = frozenset((c.pc, c.input) for c in consumers)
        self.sent = 0

    def try_acquire(self) -> WriteSlot | None:
        return self.channel.try_acquire()

    async def acquire(self) -> WriteSlot:
        return await self.channel.acquire()

    def give_back(self, slot: WriteSlot) -> None:
        self.channel.discard(slot)

    def publish(self, slot: WriteSlot, meta: FrameMeta) -> int:
        """Send ``slot`` to the consumers due ``meta.frame`` with our hop appended (the
        caller's ``meta`` is left as it is); returns how many consumers it went to."""
        hops = [*meta.hops, (self.pc, time.monotonic())]
        self.sent += 1
        # Only the planned consumers (a link from anyone else holding the secret gets
        # nothing); with broadcast every one of them, without per-frame routing.
        wanted = self.pairs if self.broadcast else {
            (c.pc, c.input) for c in self.consumers if c.gets(meta.frame)}
        to = [lk for lk in self.channel.subscribers if (lk.peer_pc, lk.input_name) in wanted]
        return self.channel.publish(slot, meta, to=to, hops=hops)

    def warm(self) -> None:
        """Touch every slot's pages (page faults now, not on frame 0)."""
        for arr in self.channel.pool.arrays:
            arr.fill(0)

    def statistics(self) -> dict[str, Any]:
        return self.channel.statistics()


class _Handler(LinkHandler):
    def __init__(self, links: ChannelLinks) -> None:
        self.links = links

    def on_link(self, link: Link) -> None:
        if link.kind == "control" and link.role == "server" and link.peer_pc is not None:
            self.links.control[link.peer_pc] = link

    def on_fss(self, link: Link, t: int, due: float) -> None:
        # Straight to the FSM (no message object, no type dispatch): this is the FSS hop.
        if link.peer_pc is not None:
            self.links.on_fss(link.peer_pc, t, due)

    def on_control(self, link: Link, kind: str, data: dict[str, Any]) -> None:
        if link.peer_pc is not None:  # straight on: the channel decoded the message once
            self.links.on_control(link.peer_pc, kind, data)

    def on_async(self, link: Link, name: str, value: Any, ts: float) -> None:
        if link.peer_pc is not None:
            self.links.on_async(link.peer_pc, name, value, ts)

    def on_closed(self, link: Link, exc: BaseException | None) -> None:
        pc = link.peer_pc if link.peer_pc is not None else -1
        why = f"link {link.name} lost" + (f": {exc}" if exc is not None else "")
        self.links.on_lost(pc, why)


class _Edge:
    """The consumer end of one frame edge (for the DRM)."""

    def __init__(self, input_name: str, source: OutputRef, delay: DelaySpec | None) -> None:
        self.input_name = input_name
        self.source = source
        self.delay = delay
        self.link: Link | None = None
        self.received = 0

    @property
    def name(self) -> str:
        return f"{self.source}->{self.input_name}"


class ChannelLinks:
    """All links of one node over :mod:`rpv_async.channel` (see the module docstring)."""

    def __init__(self, conn: Connection, plan: Plan, pc: int, secret: bytes, run_dir: str | None,
                 *, on_control: ControlHandler, on_async: AsyncHandler,
                 on_frame: Callable[[str, ReceivedFrame], None],
                 on_lost: Callable[[int, str], None],
                 on_fss: Callable[[int, int, float], None]) -> None:
        self.conn = conn
        self.plan = plan
        self.pc = pc
        self.run_dir = run_dir
        self.on_control = on_control
        self.on_async = on_async
        self.on_fss = on_fss
        self.on_frame = on_frame
        self.on_lost = on_lost
        self.node = conn.node(pc)
        me = plan.node(pc)
        self.ep = Endpoint(cluster=conn.cluster.name, pc=pc, secret=secret,
                           handler=_Handler(self), authorize=self._authorize)
        self.outputs: dict[str, _Port] = {}
        for name, spec in self.node.sync_outputs.items():
            channel = self.ep.add_output(name, spec.shape, spec.dtype, spec.buffers)
            self.outputs[name] = _Port(self.ep, pc, channel, me.outputs[name].consumers)
        self.edges: list[_Edge] = []
        for iname, ispec in self.node.inputs.items():
            for ref in ispec.sources:
                delay = ispec.delay if ispec.delay is not None and (
                    ispec.delay.source is None or ispec.delay.source == ref) else None
                self.edges.append(_Edge(iname, ref, delay))
        self.peers = control_peers(conn, plan, pc)
        self.control: dict[int, Link] = {}
        self._sock_path: str | None = None
        self.started = False
        self._drm_tg: asyncio.TaskGroup | None = None
        self._reconnects: dict[int, asyncio.Task[None]] = {}
        self._closing = False
        #: How each transport of the plan is listened on and dialled.
        self.transports: dict[TransportKind, tuple[
            Callable[[], Awaitable[None]],
            Callable[[int, dict[str, Any]], Awaitable[Link]]]] = {
                "local": (self._listen_local, self._dial_local),
                "tcp": (self._listen_tcp, self._dial_tcp)}
        if run_dir is None and any(plan.transport(pc, p) == "local" for p in self._related()):
            raise ValueError(f"PC {pc}: the plan has Unix-socket links but the node has no "
                             "run directory (build the plan with local_sockets=False)")

    def _authorize(self, peer: int, want: dict[str, Any]) -> str | None:
        """Admit an authenticated peer only for a link the plan has (issue 17: an insider
        with the secret claimed PC 77 or an input the plan lacks, took buffers it never
        gave back and, closing, failed the cluster). A refusal is logged with the peer's
        address (``link.refused``) and costs the cluster nothing: the link never opens."""
        kind = want.get("kind", "control")
        if peer == self.pc:
            return f"PC {peer} is this node"
        if peer not in self.conn.nodes:
            return f"PC {peer} is not a node of this cluster"
        open_links = [lk for lk in self.ep.links if lk.peer_pc == peer and lk.kind == kind]
        if kind == "control":
            if peer not in self.peers:
                return f"PC {peer} has no control link with PC {self.pc} in the plan"
            if any(lk.role == "server" for lk in open_links):
                return f"PC {peer} is connected already"
            return None
        output, input_name = want.get("output"), want.get("input")
        oplan = self.plan.node(self.pc).outputs.get(str(output))
        if oplan is None or oplan.is_async:  # async data rides the control links
            return f"PC {self.pc} has no sync output {output!r} in the plan"
        if (peer, input_name) not in oplan.consumer_pairs:
            return (f"{peer}.{input_name} is not a planned consumer of {self.pc}.{output} "
                    f"(planned: {', '.join(f'{p}.{i}' for p, i in oplan.consumer_pairs)})")
        if any(lk.output_name == output and lk.input_name == input_name for lk in open_links):
            return f"{peer}.{input_name} is connected to {self.pc}.{output} already"
        return None

    @property
    def refused_count(self) -> int:
        """Connections refused so far (wrong secret, cluster, version, garbage)."""
        return self.ep.refused

    def _related(self) -> set[int]:
        return self.peers | {c.pc for p in self.outputs.values() for c in p.consumers} | {
            e.source.pc for e in self.edges}

    # -- the transports (the plan chooses; these carry it out) ----------------------------
    def _sock(self, pc: int) -> str:
        assert self.run_dir is not None
        return os.path.join(self.run_dir, f"{pc}.sock")

    async def _listen_local(self) -> None:
        self._sock_path = self._sock(self.pc)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self._sock_path)
        await self.ep.listen(functools.partial(transport.listen_unix, self._sock_path))

    async def _listen_tcp(self) -> None:
        await self.ep.listen(functools.partial(
            transport.listen_tcp, self.node.host or "127.0.0.1", self.conn.tcp_port(self.pc)))

    async def _dial_local(self, pc: int, want: dict[str, Any]) -> Link:
        return await self.ep.connect(await transport.connect_unix(self._sock(pc)), **want)

    async def _dial_tcp(self, pc: int, want: dict[str, Any]) -> Link:
        return await self.ep.connect(await transport.connect_tcp(
            self.conn.node(pc).host or "127.0.0.1", self.conn.tcp_port(pc)), **want)

    async def start(self) -> None:
        """Listen, connect to every peer (retrying until it listens), and wait until every
        expected peer has connected to us."""
        kinds = {self.plan.transport(self.pc, p) for p in self._related()}
        for kind in sorted(kinds):
            await self.transports[kind][0]()
        dials = [self._dial(p, {}) for p in sorted(self.peers) if p < self.pc]
        for edge in self.edges:
            spec = self.conn.output(edge.source)
            dials.append(self._dial(edge.source.pc, {
                "output": edge.source.output, "input": edge.input_name,
                "shape": spec.shape, "dtype": spec.dtype}, edge))
        await asyncio.gather(*dials)
        expected_control = sum(1 for p in self.peers if p > self.pc)
        try:
            async with asyncio.timeout(CONNECT_TIMEOUT):
                for port in self.outputs.values():
                    await port.channel.wait_subscribers(len(port.consumers))
                await self.ep.wait_links(expected_control, kind="control", role="server")
        except TimeoutError:
            raise TransportError(
                f"not every peer connected within {CONNECT_TIMEOUT:.0f} s (is every node of "
                f"the cluster running?)") from None
        self.started = True

    async def _dial(self, pc: int, want: dict[str, Any], edge: _Edge | None = None) -> None:
        deadline = time.monotonic() + CONNECT_TIMEOUT
        dial = self.transports[self.plan.transport(self.pc, pc)][1]
        while True:
            try:
                link = await dial(pc, want)
                break
            except HandshakeError:
                raise
            except (OSError, TransportError) as exc:
                if time.monotonic() > deadline:
                    raise TransportError(f"cannot connect to PC {pc}: {exc}", peer=pc) from exc
                await asyncio.sleep(0.02)
        if edge is not None:
            if link.input is not None:  # tagged before its first frame can be decoded
                link.input.source = edge.source
            edge.link = link
        else:
            self.control[pc] = link

    async def run_drm(self) -> None:
        """The DRM: one receiver per frame edge, filing complete frames for the DPM."""
        async with asyncio.TaskGroup() as tg:
            self._drm_tg = tg
            for edge in self.edges:
                tg.create_task(self._receive(edge), name=f"DRM-{edge.name}")
            await asyncio.Event().wait()  # stays up: a reconnected edge adds a receiver

    def reconnect(self, pc: int) -> None:
        """In the background, re-open the links to a lost peer ``pc`` that will restart:
        the control link if we are the one who dials it (``pc`` < ours) and every frame
        edge it feeds us, retrying until it listens again (or we close). The restarted
        node's own start-up waits for exactly these links."""
        if self._closing or (pc in self._reconnects and not self._reconnects[pc].done()):
            return
        self._reconnects[pc] = asyncio.ensure_future(self._reconnect(pc))

    async def _reconnect(self, pc: int) -> None:
        edges = [e for e in self.edges if e.source.pc == pc]
        todo: list[_Edge | None] = [*([None] if pc in self.peers and pc < self.pc else []),
                                    *edges]
        while todo and not self._closing:
            edge = todo[0]
            want: dict[str, Any] = {}
            if edge is not None:
                spec = self.conn.output(edge.source)
                want = {"output": edge.source.output, "input": edge.input_name,
                        "shape": spec.shape, "dtype": spec.dtype}
            try:
                await self._dial(pc, want, edge)
            except (TransportError, OSError) as exc:  # not back yet (a try: CONNECT_TIMEOUT)
                log.info("link.reconnect_waiting pc=%d peer=%d error=%s", self.pc, pc, exc)
                continue
            except Exception:  # e.g. a refused handshake: keep trying, never kill the node
                log.exception("link.reconnect_failed pc=%d peer=%d", self.pc, pc)
                await asyncio.sleep(0.5)
                continue
            todo.pop(0)
            log.info("link.reconnected pc=%d peer=%d link=%s", self.pc, pc,
                     "control" if edge is None else edge.name)
            if edge is not None and self._drm_tg is not None:
                self._drm_tg.create_task(self._receive(edge), name=f"DRM-{edge.name}")

    async def _receive(self, edge: _Edge) -> None:
        """The DRM of one edge. Frames are filed from the channel's delivery callback,
        synchronously while their descriptor is decoded (no queue and no task wake-up per
        frame); this coroutine only lives as long as the link (``receive`` raises once it
        is closed, and returns nothing before, the callback taking every frame)."""
        assert edge.link is not None and edge.link.input is not None
        channel: InputChannel = edge.link.input
        channel.source = edge.source  # every frame of this edge says where it came from
        channel.set_callback(lambda frame: self._file(edge, frame))
        try:
            while True:
                self._file(edge, await channel.receive())
        except TransportError:
            return  # the link closed
        finally:
            channel.set_callback(None)

    def _file(self, edge: _Edge, frame: ReceivedFrame) -> None:
        edge.received += 1
        delay = edge.delay
        if delay is not None and frame.meta.frame in delay.frames:
            # Fault injection: this edge delivers the chosen frames late.
            def late(f: ReceivedFrame = frame, name: str = edge.input_name) -> None:
                f.arrival = time.monotonic()
                self.on_frame(name, f)

            asyncio.get_running_loop().call_later(delay.ms / 1000.0, late)
            return
        self.on_frame(edge.input_name, frame)

    def send_fss(self, pc: int, t: int, due: float) -> None:
        link = self.control.get(pc)
        if link is not None:
            link.send_fss(t, due)

    def send_control(self, pc: int, kind: str, data: dict[str, Any] | None = None) -> None:
        link = self.control.get(pc)
        if link is not None:
            link.send_control(kind, data or {})

    def send_async(self, pc: int, name: str, value: Any, ts: float) -> None:
        link = self.control.get(pc)
        if link is not None:
            link.send_async(name, value, ts)

    async def close(self) -> None:
        self._closing = True
        for task in self._reconnects.values():
            task.cancel()
        await self.ep.aclose(close_timeout=1.0)
        if self._sock_path is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._sock_path)

    def statistics(self) -> dict[str, Any]:
        return {"outputs": {n: p.statistics() for n, p in self.outputs.items()},
                "inputs": {e.name: {"received": e.received,
                                    "mode": e.link.mode if e.link else None}
                           for e in self.edges},
                "refused": self.refused_count}

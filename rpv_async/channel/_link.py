"""A :class:`Link` is one authenticated connection between two nodes, on any transport.

The consumer (client) opens it and says in its HELLO what it wants: frames of one producer
output (``kind="frames"``), or nothing but control traffic (``kind="control"``, e.g. a camera node's link to the sync node that sends it
FSS). Once the handshake (see :mod:`rpv_async.wire._handshake`) succeeds:

* frames flow producer → consumer (a descriptor on a shared-memory link, ``mode="shm"``; the
  payload on a copying link, ``mode="copy"``), credits consumer → producer;
* FSS, CONTROL and ASYNC messages may flow either way: ``send_fss``, ``send_control``,
  ``send_async``; inbound ones go to the link's :class:`LinkHandler`.

A malformed message, a frame that disagrees with the edge, or a failed handshake closes only
this link, with a logged, specific error (``link.protocol_error``/``link.refused``); the
handler's ``on_closed`` gets the exception.
"""

from __future__ import annotations

import asyncio
import logging
import os
import threading
from typing import TYPE_CHECKING, Any

from rpv_async._exceptions import (
    FrameMismatchError,
    HandshakeError,
    ProtocolError,
    RpvError,
    TransportError,
)
from rpv_async.channel._input import InputChannel
from rpv_async.channel._output import OutputChannel
from rpv_async.channel._pool import BufferPool
from rpv_async.transport import Transport
from rpv_async.wire import (
    HANDSHAKE_MAX_HEADER,
    MAX_HEADER,
    PREAMBLE,
    AsyncMessage,
    Challenge,
    Control,
    ControlKind,
    Credit,
    Decoder,
    Event,
    FrameHeader,
    FrameSpec,
    Fss,
    Hello,
    Kind,
    Proof,
    Welcome,
    client_mac,
    describe,
    encode_async,
    encode_challenge,
    encode_control,
    encode_credit,
    encode_fss,
    encode_hello,
    encode_proof,
    encode_welcome,
    new_nonce,
    server_mac,
    verify,
)

if TYPE_CHECKING:
    from rpv_async.channel._endpoint import Endpoint

__all__ = ["Link", "LinkHandler"]

log = logging.getLogger(__name__)

#: Most buffers a producer may announce for one edge (each is mapped by the consumer).
MAX_BUFFERS = 1024
#: Decoder buffer of an open link (a handshake uses PREAMBLE + HANDSHAKE_MAX_HEADER).
LINK_BUFFER = 1 << 16
_OPEN_CLIENT = frozenset({Kind.FRAME, Kind.FSS, Kind.ASYNC, Kind.CONTROL})
_OPEN_SERVER = frozenset({Kind.CREDIT, Kind.FSS, Kind.ASYNC, Kind.CONTROL})


class LinkHandler:
    """Callbacks for inbound control traffic; subclass and override what you need.

    Called on the event-loop thread, synchronously while the message is decoded: keep them
    short (put work in a queue or set an event). An exception is logged and ignored.
    """

    def on_link(self, link: Link) -> None:
        """A link finished its handshake (both sides; before any message on it arrives)."""

    def on_fss(self, link: Link, t: int, due: float) -> None:
        """FSS number ``t``, due at ``due`` (``time.monotonic()`` seconds of the sync node)."""

    def on_control(self, link: Link, kind: str, data: dict[str, Any]) -> None:
        """A CONTROL message (``epoch``, ``done``, ``stats``, ``error``, ...)."""

    def on_async(self, link: Link, name: str, value: Any, ts: float) -> None:
        """An ASYNC value (async data rides the control links)."""

    def on_closed(self, link: Link, exc: BaseException | None) -> None:
        """The link closed: ``exc`` is None for a clean close, else why."""


class Link:
    """One connection; made by :class:`~rpv_async.channel.Endpoint` (``connect``/``accept``).

    Attributes:
        role: ``"client"`` (the consumer, which connected) or ``"server"``.
        peer_pc: the other side's PC number (known after the handshake).
        kind: ``"frames"`` or ``"control"``.
        output_name / input_name: producer output and consumer input this link serves.
        mode: ``"shm"`` (descriptor + memfd, same host) or ``"copy"`` (payload on the wire).
        input: the consumer's :class:`InputChannel` (client, ``kind="frames"``).
        output: the producer's channel this link subscribes to (server side).
        handler: the :class:`LinkHandler` for inbound FSS/CONTROL/ASYNC; assignable.
    """

    def __init__(self, endpoint: Endpoint, transport: Transport, role: str, *,
                 want: dict[str, Any] | None = None, handshake_timeout: float = 5.0) -> None:
        self.endpoint = endpoint
        self.transport = transport
        self.role = role
        self.local_pc = endpoint.pc
        self.peer_pc: int | None = None
        self.want: dict[str, Any] = dict(want or {})
        self.kind: str = self.want.get("kind", "control")
        self.output_name: str | None = self.want.get("output")
        self.input_name: str | None = self.want.get("input")
        self.mode = "shm" if transport.supports_fds else "copy"
        self.input: InputChannel | None = None
        self.output: OutputChannel | None = None
        self.handler: LinkHandler = endpoint.handler
        self.state = "handshake"
        self.error: BaseException | None = None
        loop = asyncio.get_running_loop()
        self.ready: asyncio.Future[Link] = loop.create_future()
        self.ready.add_done_callback(_consume_exception)
        self._nonce = new_nonce()
        self._peer_nonce = b""
        self._fds: list[int] = []
        self._credits: list[bytes] = []
        self._credit_batch: list[bytes] = []
        self._loop = loop
        self._thread = threading.get_ident()
        # Until the peer has proved the secret it may make us hold only a small buffer
        # (HANDSHAKE_MAX_HEADER); the full one comes with the open link (_open).
        self.decoder = Decoder(edge=self.name, max_header=HANDSHAKE_MAX_HEADER,
                               buffer_size=PREAMBLE + HANDSHAKE_MAX_HEADER)
        self.decoder.allowed = frozenset(
            {Kind.HELLO} if role == "server" else {Kind.CHALLENGE, Kind.CONTROL})
        self._timer = loop.call_later(handshake_timeout, self._on_timeout, handshake_timeout)
        self.counters = {"frames_in": 0, "frames_out": 0, "credits_in": 0, "credits_out": 0,
                         "fss_in": 0, "fss_out": 0, "control_in": 0, "control_out": 0,
                         "async_in": 0, "async_out": 0}
        if role == "server" and hasattr(transport, "receive_fds"):
            transport.receive_fds = False  # a consumer never sends fds; the kernel drops any
        transport.start(self)
        if role == "client":
            self._send(encode_hello(endpoint.cluster, endpoint.pc, self._nonce, self.want))

    # -- identity -----------------------------------------------------------------------

    @property
    def name(self) -> str:
        """``"1.out->2.in"`` for a data link, ``"1->2"`` for a control link (producer first)."""
        me, peer = str(self.local_pc), "?" if self.peer_pc is None else str(self.peer_pc)
        server, client = (me, peer) if self.role == "server" else (peer, me)
        if self.kind == "control":
            return f"{server}->{client}"
        return f"{server}.{self.output_name}->{client}.{self.input_name}"

    def __repr__(self) -> str:
        return f"Link({self.name!r}, role={self.role}, mode={self.mode}, state={self.state})"

    # -- sending control traffic ----------------------------------------------------------

    def send_fss(self, t: int, due: float) -> bool:
        """Send FSS ``t`` (due at ``due``). Never blocks; False if the link is closed."""
        if self._send(encode_fss(t, due)):
            self.counters["fss_out"] += 1
            return True
        return False

    def send_control(self, kind: str, data: dict[str, Any] | None = None) -> bool:
        """Send a CONTROL message (``data`` msgpack-able). False if the link is closed."""
        if self._send(encode_control(kind, data)):
            self.counters["control_out"] += 1
            return True
        return False

    def send_async(self, name: str, value: Any, ts: float) -> bool:
        """Send one ASYNC value on this link. Never blocks; False if the link is closed."""
        if self._send(encode_async(name, value, ts)):
            self.counters["async_out"] += 1
            return True
        return False

    def close(self) -> None:
        """Close the connection (idempotent); ``on_closed(link, None)`` follows."""
        self.transport.close()

    async def wait_closed(self) -> None:
        await self.transport.wait_closed()

    def statistics(self) -> dict[str, Any]:
        """Counters for this link (frames, credits, FSS, control, async, bytes, state)."""
        stats: dict[str, Any] = {"name": self.name, "role": self.role, "mode": self.mode,
                                 "kind": self.kind, "state": self.state,
                                 "bytes_in": self.transport.bytes_received,
                                 "bytes_out": self.transport.bytes_sent,
                                 "write_buffer": self.transport.write_buffer_size(),
                                 **self.counters}
        if isinstance(self.output, OutputChannel):
            stats["credits_outstanding"] = len(self.output.subscribers.get(self, ()))
        if self.input is not None:
            stats["input"] = self.input.statistics()
        if self.error is not None:
            stats["error"] = str(self.error)
        return stats

    # -- Receiver protocol (called by the transport) --------------------------------------

    def get_buffer(self) -> memoryview:
        return self.decoder.get_buffer()

    def pending_bytes(self) -> int:
        """Bytes still due for the message being received (0 between messages)."""
        return self.decoder.pending_bytes()

    def buffer_updated(self, nbytes: int) -> None:
        try:
            for event in self.decoder.buffer_updated(nbytes):
                self._dispatch(event)
                if self.state == "closed":
                    return
        except RpvError as exc:
            self._fail(exc)
        except Exception as exc:  # a bug here must close this link, not the node's loop
            log.exception("link.internal_error link=%s", self.name)
            self._fail(ProtocolError(f"internal error: {exc!r}", edge=self.name))

    def fds_received(self, fds: list[int]) -> None:
        if self.state != "handshake" or self.role != "client":
            for fd in fds:
                os.close(fd)
            self._fail(ProtocolError("unexpected file descriptors", edge=self.name))
            return
        self._fds.extend(fds)

    def connection_lost(self, exc: BaseException | None) -> None:
        if self.state == "closed":
            return
        was_open = self.state == "open"
        self.state = "closed"
        self._timer.cancel()
        if exc is None and not self.decoder.idle:
            try:
                self.decoder.eof()
            except ProtocolError as trunc:
                exc = trunc
                log.warning("link.protocol_error link=%s peer=%s error=%s", self.name,
                            self.transport.extra("peer"), trunc)
        if self.error is None:
            self.error = exc
        for fd in self._fds:
            os.close(fd)
        self._fds.clear()
        # Link and transport refer to each other: without this the decoder's buffer
        # (64 KiB) lived until a full collection, per dead connection.
        self.decoder.release()
        if self.output is not None:
            self.output._detach(self)
        if self.input is not None:
            self.input._close(self.error)
            self.input.pool.close()
        if not self.ready.done():
            err = exc if isinstance(exc, RpvError) else TransportError(
                "connection closed during the handshake", peer=self.transport.extra("peer"))
            log.warning("link.refused link=%s peer=%s error=%s", self.name,
                        self.transport.extra("peer"), err)
            self.ready.set_exception(err)
        self.endpoint._link_closed(self)
        if was_open:
            self._call("on_closed", self.error)

    # -- internals ----------------------------------------------------------------------

    def _send(self, data: bytes, fds: list[int] | None = None) -> bool:
        if self.state == "closed" or self.transport.is_closing():
            return False
        try:
            self.transport.send(data, fds=fds or ())
        except TransportError:
            return False
        return True

    def _send_frame(self, header: bytes, payload: memoryview | None) -> None:
        """Used by OutputChannel.publish; raises TransportError when closing."""
        if self.state != "open":
            raise TransportError("link not open", edge=self.name)
        if payload is None:
            self.transport.send(header)
        else:
            self.transport.send(header, payload)
        self.counters["frames_out"] += 1

    def _send_credit(self, index: int) -> None:
        # Credits are coalesced until the end of this loop iteration: a consumer that drains
        # several queued frames returns their credits in one write (on loopback each write
        # costs the peer's whole receive path, tens of microseconds). A consumer that waits
        # for its next frame yields to the loop, so a lone credit still leaves at once.
        if threading.get_ident() != self._thread:
            # release() called from a worker thread (a user task): hop onto the loop.
            self._loop.call_soon_threadsafe(self._send_credit, index)
            return
        self._credit_batch.append(self._credits[index])
        if len(self._credit_batch) == 1:
            self._loop.call_soon(self._flush_credits)

    def _flush_credits(self) -> None:
        batch = self._credit_batch
        if not batch:
            return
        self._credit_batch = []
        if self._send(batch[0] if len(batch) == 1 else b"".join(batch)):
            self.counters["credits_out"] += len(batch)

    def _call(self, method: str, *args: Any) -> None:
        try:
            getattr(self.handler, method)(self, *args)
        except Exception:
            log.exception("link.handler_failed link=%s callback=%s", self.name, method)

    def _fail(self, exc: RpvError, *, graceful: bool = False) -> None:
        if self.state == "closed":
            return
        if self.state == "handshake" and not isinstance(exc, HandshakeError | FrameMismatchError):
            exc = HandshakeError(f"handshake failed: {exc}", peer=self.transport.extra("peer"))
        self.error = exc
        event = "link.refused" if self.state == "handshake" else "link.protocol_error"
        log.warning("%s link=%s peer=%s error=%s", event, self.name,
                    self.transport.extra("peer"), exc)
        if not self.ready.done():
            self.ready.set_exception(exc)
        if graceful:
            self.transport.close()  # let a "refused" message reach the peer first
        else:
            self.transport.abort(exc)

    def _refuse(self, reason: str, **details: Any) -> None:
        """Server side: tell the client why (after it proved the secret, or for a version/
        cluster mismatch) and close."""
        self._send(encode_control(ControlKind.REFUSED, {"reason": reason, **details}))
        self._fail(HandshakeError(reason, peer=self.transport.extra("peer")), graceful=True)

    def _on_timeout(self, seconds: float) -> None:
        if self.state == "handshake":
            self._fail(HandshakeError(f"handshake timed out after {seconds:g} s",
                                      peer=self.transport.extra("peer")))

    def _open(self) -> None:
        self.state = "open"
        self._timer.cancel()
        self.decoder.edge = self.name
        self.decoder.max_header = MAX_HEADER
        self.decoder.reserve(LINK_BUFFER)
        if self.input is not None:
            self.input.edge = self.name
        self.endpoint._link_opened(self)
        self._call("on_link")
        self.ready.set_result(self)

    def _dispatch(self, ev: Event) -> None:
        if self.state == "open":
            if isinstance(ev, FrameHeader):
                assert self.input is not None  # the decoder refuses frames without expect
                self.input._on_frame(ev)
                self.counters["frames_in"] += 1
            elif isinstance(ev, Credit):
                out = self.output
                if not isinstance(out, OutputChannel) or not out._credit(self, ev.index):
                    raise ProtocolError(f"CREDIT for buffer {ev.index}, which this consumer "
                                        "does not hold", edge=self.name)
                self.counters["credits_in"] += 1
            elif isinstance(ev, Fss):
                self.counters["fss_in"] += 1
                self._call("on_fss", ev.t, ev.due)
            elif isinstance(ev, Control):
                self.counters["control_in"] += 1
                self._call("on_control", ev.kind, ev.data)
            elif isinstance(ev, AsyncMessage):
                self.counters["async_in"] += 1
                self._call("on_async", ev.name, ev.value, ev.ts)
            return
        if self.role == "server":
            self._server_handshake(ev)
        else:
            self._client_handshake(ev)

    # -- handshake, server side ----------------------------------------------------------

    def _server_handshake(self, ev: Event) -> None:
        ep = self.endpoint
        if isinstance(ev, Hello):
            self.peer_pc = ev.pc
            self.want = ev.want
            self.kind = str(ev.want.get("kind", "control"))
            self.output_name = ev.want.get("output")
            self.input_name = ev.want.get("input")
            self.decoder.edge = self.name
            if ev.cluster != ep.cluster:
                self._refuse(f"wrong cluster {ev.cluster!r} (this is cluster {ep.cluster!r})")
                return
            self._peer_nonce = ev.nonce
            mac = server_mac(ep.secret, ep.cluster, ev.pc, ep.pc, ev.nonce, self._nonce,
                             ev.want)
            self._send(encode_challenge(ep.cluster, ep.pc, self._nonce, mac))
            self.decoder.allowed = frozenset({Kind.PROOF})
        elif isinstance(ev, Proof):
            assert self.peer_pc is not None
            expected = client_mac(ep.secret, ep.cluster, self.peer_pc, ep.pc, self._peer_nonce,
                                  self._nonce, self.want)
            if not verify(expected, ev.mac):
                # Say no more than "refused" to a peer that cannot prove the secret.
                self._send(encode_control(ControlKind.REFUSED, {"reason": "handshake refused"}))
                self._fail(HandshakeError("wrong cluster secret",
                                          peer=self.transport.extra("peer")), graceful=True)
                return
            self._server_accept()

    def _server_accept(self) -> None:
        ep = self.endpoint
        if ep.authorize is not None:
            assert self.peer_pc is not None
            try:
                reason = ep.authorize(self.peer_pc, dict(self.want))
            except Exception as exc:  # a buggy policy refuses rather than admits
                log.exception("link.authorize_failed link=%s", self.name)
                reason = f"authorization failed: {exc}"
            if reason is not None:
                self._refuse(reason)
                return
        info: dict[str, Any] = {"pc": ep.pc, "kind": self.kind, "mode": self.mode}
        fds: list[int] = []
        if self.kind == "frames":
            out = ep.outputs.get(str(self.output_name))
            if out is None:
                self._refuse(f"PC {ep.pc} has no output {self.output_name!r} "
                             f"(it has {sorted(ep.outputs)})")
                return
            try:
                want = FrameSpec.of(self.want.get("shape", ()), str(self.want.get("dtype")))
            except Exception as exc:  # numpy's dtype parser raises many kinds
                self._refuse(f"bad shape/dtype in the request: {exc}")
                return
            if want.shape != out.spec.shape or want.dtype != out.spec.dtype:
                self._refuse("frame mismatch", expected=describe(want.shape, want.dtype),
                             actual=describe(out.spec.shape, out.spec.dtype))
                return
            info.update(shape=list(out.spec.shape), dtype=out.spec.dtype, buffers=out.buffers)
            if self.mode == "shm":
                fds = [out.pool.fd]
            self.output = out
            self.decoder.buffers = out.buffers
        elif self.kind != "control":
            self._refuse(f"unknown link kind {self.kind!r}")
            return
        self._send(encode_welcome(info), fds)
        self.decoder.allowed = _OPEN_SERVER
        if self.output is not None:
            self.output._attach(self)
        self._open()

    # -- handshake, client side ----------------------------------------------------------

    def _client_handshake(self, ev: Event) -> None:
        ep = self.endpoint
        if isinstance(ev, Control) and ev.kind == ControlKind.REFUSED:
            reason = str(ev.data.get("reason", "refused"))
            if "expected" in ev.data:
                # The server's "expected" is what we asked for; "actual" is what it has.
                raise FrameMismatchError(edge=self.name, expected=str(ev.data["expected"]),
                                         actual=str(ev.data.get("actual")))
            raise HandshakeError(f"refused by the peer: {reason}",
                                 peer=self.transport.extra("peer"))
        if isinstance(ev, Challenge):
            self.peer_pc = ev.pc
            self.decoder.edge = self.name
            if ev.cluster != ep.cluster:
                raise HandshakeError(f"peer is in cluster {ev.cluster!r}, not {ep.cluster!r}",
                                     peer=self.transport.extra("peer"))
            expected = server_mac(ep.secret, ep.cluster, ep.pc, ev.pc, self._nonce, ev.nonce,
                                  self.want)
            if not verify(expected, ev.mac):
                raise HandshakeError("peer could not prove the cluster secret (wrong secret?)",
                                     peer=self.transport.extra("peer"))
            self._send(encode_proof(client_mac(ep.secret, ep.cluster, ep.pc, ev.pc, self._nonce,
                                               ev.nonce, self.want)))
            self.decoder.allowed = frozenset({Kind.WELCOME, Kind.CONTROL})
        elif isinstance(ev, Welcome):
            self._client_accept(ev.info)

    def _client_accept(self, info: dict[str, Any]) -> None:
        mode = info.get("mode", "copy")
        if mode not in ("shm", "copy"):
            raise ProtocolError(f"WELCOME announces mode {str(mode):.40}", edge=self.name)
        if self.kind == "frames":
            want = FrameSpec.of(self.want["shape"], self.want["dtype"])
            shape, dtype = info.get("shape", ()), info.get("dtype")
            if (type(shape) is not list or len(shape) > 32 or any(type(s) is not int
                                                                   for s in shape)
                    or type(dtype) is not str or len(dtype) > 64):
                raise ProtocolError("WELCOME with a malformed shape/dtype", edge=self.name)
            try:
                got = FrameSpec.of(shape, dtype)
            except Exception as exc:  # numpy's dtype parser raises many kinds
                raise ProtocolError(f"WELCOME with a bad dtype {dtype!r}: {exc}",
                                    edge=self.name) from exc
            if got != want:
                raise FrameMismatchError(edge=self.name, expected=str(want), actual=str(got))
            buffers = info.get("buffers", 0)
            if type(buffers) is not int or not 1 <= buffers <= MAX_BUFFERS:
                # A bound on what a peer may make us map (the plan has a handful).
                raise ProtocolError(f"WELCOME announces {buffers!r:.40} buffers (1 to "
                                    f"{MAX_BUFFERS})", edge=self.name)
            if mode == "shm":
                if not self._fds:
                    raise ProtocolError("shared-memory WELCOME arrived without its memfd",
                                        edge=self.name)
                pool = BufferPool.attach(self._fds.pop(0), want.shape, want.dtype, buffers)
            else:
                pool = BufferPool(want.shape, want.dtype, buffers,
                                  name=f"rpv-{self.local_pc}-{self.input_name}-recv")
            self.mode = mode
            self.input = InputChannel(self.name, want, pool, mode, self._send_credit)
            self._credits = [encode_credit(i) for i in range(buffers)]
            if mode == "copy":
                self.decoder.payload_target = self.input._payload_target
            self.decoder.expect = want
            self.decoder.buffers = buffers
        self.decoder.allowed = _OPEN_CLIENT
        if hasattr(self.transport, "receive_fds"):
            self.transport.receive_fds = False  # no fds after the handshake: cheaper reads
        self._open()


def _consume_exception(fut: asyncio.Future[Link]) -> None:
    # A failed handshake nobody awaits (server side) must not warn "exception never retrieved".
    if not fut.cancelled():
        fut.exception()

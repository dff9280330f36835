"""In-memory transports and links for tests: no sockets, deterministic, same code paths.

* :func:`memory_pair` — two connected :class:`MemoryTransport` ends. Bytes are delivered on
  the next loop iteration (``call_soon``), piecewise into the receiver's buffers exactly like
  a socket would; fds are passed as ``os.dup`` copies (like SCM_RIGHTS), so the shared-memory
  path of the channels is exercised without a socket. ``fd_passing=False`` makes a pair that
  behaves like TCP (the channels then copy payloads into the consumer's receive pool).
* :class:`MemoryNetwork` — named listeners for :class:`~rpv_async.channel.Endpoint`:
  ``net.listen("1", producer)`` then ``link = await net.connect("1", consumer, output=...)``.

Example::

    net = MemoryNetwork()
    producer = Endpoint(cluster="t", pc=1, secret=b"k")
    out = producer.add_output("out", shape=(4,), dtype="uint8", buffers=2)
    net.listen("1", producer)
    consumer = Endpoint(cluster="t", pc=2, secret=b"k")
    link = await net.connect("1", consumer, output="out", input="in", shape=(4,), dtype="uint8")
"""

from __future__ import annotations

import asyncio
import os
from collections import deque
from typing import TYPE_CHECKING, Any

from rpv_async._exceptions import TransportError
from rpv_async.transport._base import BytesLike, Transport

if TYPE_CHECKING:
    from rpv_async.channel import Endpoint, Link

__all__ = ["MemoryNetwork", "MemoryTransport", "memory_pair"]


class MemoryTransport(Transport):
    """One end of an in-process connection made by :func:`memory_pair`."""

    kind = "memory"

    def __init__(self, name: str, *, fd_passing: bool, max_chunk: int | None) -> None:
        super().__init__()
        self.supports_fds = fd_passing
        self.name = name
        self.peer: MemoryTransport | None = None
        self._inbox: deque[tuple[memoryview, list[int]]] = deque()
        self._inbox_bytes = 0
        self._scheduled = False
        self._closing = False
        self._peer_gone = False
        self._max_chunk = max_chunk
        self._loop = asyncio.get_running_loop()

    def _extra(self, name: str, default: Any) -> Any:
        if name == "peer":
            return f"memory:{self.peer.name}" if self.peer is not None else default
        if name == "sockname":
            return f"memory:{self.name}"
        return default

    def _start_reading(self) -> None:
        self._schedule()

    def send(self, *chunks: BytesLike, fds: tuple[int, ...] | list[int] = ()) -> None:
        if fds and not self.supports_fds:
            raise TransportError("this memory transport does not pass fds", peer=self.name)
        peer = self.peer
        if self._closing or peer is None or peer._closing:
            raise TransportError("send on a closed connection", peer=self.name)
        data = b"".join(memoryview(c).cast("B") for c in chunks)
        if fds and not data:
            raise TransportError("fds must travel with at least one byte", peer=self.name)
        self.bytes_sent += len(data)
        peer._inbox.append((memoryview(data), [os.dup(fd) for fd in fds]))
        peer._inbox_bytes += len(data)
        peer._schedule()

    def write_buffer_size(self) -> int:
        # Bytes the peer has not consumed yet: makes ``busy`` meaningful for flow control.
        return self.peer._inbox_bytes if self.peer is not None else 0

    def _schedule(self) -> None:
        if not self._scheduled and self._receiver is not None and not self._closing:
            self._scheduled = True
            self._loop.call_soon(self._pump)

    def _pump(self) -> None:
        self._scheduled = False
        receiver = self._receiver
        was_busy = self.peer is not None and self.peer.busy
        while self._inbox and receiver is not None and not self._closing:
            data, fds = self._inbox[0]
            if fds:
                receiver.fds_received(fds)
                self._inbox[0] = (data, [])
            buf = receiver.get_buffer()
            n = min(len(buf), len(data))
            if self._max_chunk is not None:
                n = min(n, self._max_chunk)
            buf[:n] = data[:n]
            if n == len(data):
                self._inbox.popleft()
            else:
                self._inbox[0] = (data[n:], [])
            self._inbox_bytes -= n
            if not self._hand_over(receiver, n):
                return
        if was_busy and self.peer is not None and not self.peer.busy:
            self.peer._writable()
        if self._peer_gone and not self._inbox:
            self._abort(None)

    def is_closing(self) -> bool:
        return self._closing

    def _abort(self, exc: BaseException | None) -> None:
        if self._closing:
            return
        self._closing = True
        for _, fds in self._inbox:
            for fd in fds:
                os.close(fd)
        self._inbox.clear()
        self._inbox_bytes = 0
        self._finish(exc)
        peer = self.peer
        if peer is not None and not peer._closing:
            # The peer sees end of stream after what it already received.
            self._loop.call_soon(peer._peer_closed)

    def _peer_closed(self) -> None:
        if self._receiver is None:
            self._peer_gone = True  # end of stream once started and drained
            return
        if self._inbox and not self._closing:
            self._pump()  # deliver what was sent before the close
        self._abort(None)


def memory_pair(*, fd_passing: bool = True, max_chunk: int | None = None,
                names: tuple[str, str] = ("a", "b")) -> tuple[MemoryTransport, MemoryTransport]:
    """Two connected in-memory transports. Call inside a running event loop.

    ``max_chunk`` caps the bytes delivered per ``buffer_updated`` call, to test decoders
    against arbitrarily split streams.
    """
    a = MemoryTransport(names[0], fd_passing=fd_passing, max_chunk=max_chunk)
    b = MemoryTransport(names[1], fd_passing=fd_passing, max_chunk=max_chunk)
    a.peer, b.peer = b, a
    return a, b


class MemoryNetwork:
    """Named in-memory listeners, for wiring :class:`~rpv_async.channel.Endpoint` s in tests.

    ``fd_passing=False`` makes every connection behave like TCP (payload copied into the
    consumer's receive pool) instead of like a Unix socket (shared-memory descriptors).
    """

    def __init__(self, *, fd_passing: bool = True) -> None:
        self.fd_passing = fd_passing
        self._listeners: dict[str, Endpoint] = {}

    def listen(self, name: str, endpoint: Endpoint) -> str:
        """Register ``endpoint`` as listening under ``name``; returns ``name``."""
        if name in self._listeners:
            raise TransportError("address already in use", peer=f"memory:{name}")
        self._listeners[name] = endpoint
        return name

    def unlisten(self, name: str) -> None:
        self._listeners.pop(name, None)

    async def connect(self, name: str, endpoint: Endpoint, **want: Any) -> Link:
        """Connect ``endpoint`` to the listener ``name``; ``want`` as for
        :meth:`Endpoint.connect` (``output=``, ``input=``, ``shape=``, ``dtype=``)."""
        server = self._listeners.get(name)
        if server is None:
            raise TransportError("connection refused (nobody listens)", peer=f"memory:{name}")
        client_end, server_end = memory_pair(fd_passing=self.fd_passing,
                                             names=(f"{name}-client", name))
        server.accept(server_end)
        return await endpoint.connect(client_end, **want)

"""Transports: one tiny interface (:class:`Transport`), three implementations side by side.

* :class:`UnixTransport` — Unix-domain stream socket with SCM_RIGHTS fd passing (same host;
  carries shared-memory descriptors, the memfds travel once per connection);
* :class:`TcpTransport` — TCP with ``TCP_NODELAY``, ``asyncio.BufferedProtocol`` reception
  straight into the receiver's buffer (across hosts);
* ``rpv_async.testing.memory.MemoryTransport`` — in-process pair for tests (passes fds too).

Listeners (:func:`listen_unix`, :func:`listen_tcp`) bind exactly the address given and return
once ready, with the bound address in ``.address`` (the :class:`Listener` protocol). A new
transport is a module here with its ``listen_*``/``connect_*``; an
:class:`~rpv_async.channel.Endpoint` takes any of them (``Endpoint.listen``,
``Endpoint.connect``), so the channel layer needs no change for it.
"""

from __future__ import annotations

from rpv_async.transport._base import HIGH_WATER, BytesLike, Listener, Receiver, Transport
from rpv_async.transport._tcp import TcpListener, TcpTransport, connect_tcp, listen_tcp
from rpv_async.transport._unix import UnixListener, UnixTransport, connect_unix, listen_unix

__all__ = [
    "HIGH_WATER",
    "BytesLike",
    "Listener",
    "Receiver",
    "TcpListener",
    "TcpTransport",
    "Transport",
    "UnixListener",
    "UnixTransport",
    "connect_tcp",
    "connect_unix",
    "listen_tcp",
    "listen_unix",
]

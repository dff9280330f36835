"""Async-data channels: values not tied to frames (feedback, control), latest value wins.

The sender never blocks: when a consumer's link is busy (its write queue above the high-water
mark) the value waits as that link's *pending* value, and a newer value replaces it (counted
``superseded``); it is sent as soon as the link drains. The receiver keeps the newest ``num``
values with their timestamps.
"""

from __future__ import annotations

import asyncio
import functools
import time
from collections import deque
from typing import TYPE_CHECKING, Any

from rpv_async._exceptions import TransportError
from rpv_async.wire import encode_async

if TYPE_CHECKING:
    from rpv_async.channel._link import Link

__all__ = ["AsyncInput", "AsyncOutput"]


class AsyncOutput:
    """Producer end of async output ``name`` (made by ``Endpoint.add_async_output``)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.subscribers: dict[Link, bytes | None] = {}  # link -> pending encoded value
        self.sent = 0
        self.values = 0
        self.dropped: dict[str, int] = {}

    def send(self, value: Any, ts: float | None = None) -> None:
        """Send ``value`` (any msgpack-able value) to every consumer; never blocks.

        ``ts`` defaults to ``time.monotonic()``. Raises ``TypeError`` if ``value`` cannot
        be msgpack-encoded.
        """
        message = encode_async(self.name, value, time.monotonic() if ts is None else ts)
        self.values += 1
        for link in list(self.subscribers):
            pending = self.subscribers[link]
            if link.transport.busy:
                if pending is not None:
                    self._drop("superseded")
                else:
                    link.transport.when_writable(functools.partial(self._flush, link))
                self.subscribers[link] = message
                continue
            self._send(link, message)

    def _flush(self, link: Link) -> None:
        message = self.subscribers.get(link)
        if message is None:
            return
        if link.transport.busy:
            link.transport.when_writable(functools.partial(self._flush, link))
            return
        self.subscribers[link] = None
        self._send(link, message)

    def _send(self, link: Link, message: bytes) -> None:
        try:
            link.transport.send(message)
            self.sent += 1
        except TransportError:
            self._drop("closed")

    def _attach(self, link: Link) -> None:
        self.subscribers[link] = None

    def _detach(self, link: Link) -> None:
        self.subscribers.pop(link, None)

    def _drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def statistics(self) -> dict[str, Any]:
        return {"name": self.name, "consumers": len(self.subscribers), "values": self.values,
                "sent": self.sent, "pending": sum(m is not None for m in
                                                  self.subscribers.values()),
                "dropped": dict(self.dropped)}


class AsyncInput:
    """Consumer end of one async edge: the newest ``num`` values, each with its timestamp."""

    def __init__(self, edge: str, name: str, num: int) -> None:
        if num < 1:
            raise ValueError(f"async input {edge}: num must be >= 1, got {num}")
        self.edge = edge
        self.name = name
        self.num = num
        self._values: deque[tuple[Any, float]] = deque(maxlen=num)
        self.count = 0
        self._waiters: list[asyncio.Future[None]] = []
        self.is_closed = False

    def latest(self) -> tuple[Any, float] | None:
        """``(value, ts)`` of the newest value, or None if none arrived yet."""
        return self._values[-1] if self._values else None

    def values(self) -> list[tuple[Any, float]]:
        """Up to ``num`` newest ``(value, ts)`` pairs, oldest first."""
        return list(self._values)

    async def wait(self, count: int | None = None) -> tuple[Any, float]:
        """Wait until more than ``count`` values have arrived in total (default: the
        current total, i.e. wait for the next one); return the newest."""
        target = self.count if count is None else count
        while self.count <= target:
            if self.is_closed:
                raise TransportError("link closed", edge=self.edge)
            fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
            self._waiters.append(fut)
            await fut
        latest = self.latest()
        assert latest is not None
        return latest

    def statistics(self) -> dict[str, Any]:
        return {"edge": self.edge, "num": self.num, "count": self.count,
                "depth": len(self._values), "closed": self.is_closed}

    def _on_value(self, value: Any, ts: float) -> None:
        self._values.append((value, ts))
        self.count += 1
        self._wake()

    def _close(self) -> None:
        self.is_closed = True
        self._wake()

    def _wake(self) -> None:
        waiters, self._waiters = self._waiters, []
        for fut in waiters:
            if not fut.done():
                fut.set_result(None)

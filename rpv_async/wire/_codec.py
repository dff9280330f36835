"""The rpv wire format: a sans-I/O codec (no sockets, no asyncio, no clocks).

Every message is a fixed 12-byte *preamble*, a msgpack *header*, and (FRAME only) a raw
*payload*::

    offset  size  field
    0       2     magic  b"RV"
    2       1     protocol version (``VERSION``)
    3       1     message kind (``Kind``)
    4       4     header length, little-endian u32 (<= the decoder's ``max_header``)
    8       4     payload length, little-endian u32 (FRAME only; 0 for every other kind)

Because the payload length is in the preamble and the frame's buffer index is in the header,
a receiver knows where the payload goes *before* it reads any payload byte: the
:class:`Decoder` asks its ``payload_target`` callback for the destination (a slot of a
shared-memory receive pool) and then hands that memoryview out from :meth:`Decoder.get_buffer`
so the transport reads the payload straight into it.

Headers are msgpack arrays (positional, to keep them small and fast):

=========  ==================================================================================
HELLO      ``[cluster, pc, nonce, want]`` — client opens; ``want`` is a dict naming the
           producer output it wants, its own input, the kind and the shape/dtype it expects
CHALLENGE  ``[cluster, pc, nonce, mac]`` — server's nonce and its proof of the secret
PROOF      ``[mac]`` — client's proof of the secret
WELCOME    ``[info]`` — server accepts; ``info`` describes the output (shape, dtype, buffers,
           mode ``"shm"`` or ``"copy"``); in ``shm`` mode the pool's memfd rides along
FRAME      ``[frame, capture_ts, hops, flags, shape, dtype, index, sent_ts]``
CREDIT     ``[index]`` — the consumer released producer buffer ``index``
FSS        ``[t, due]`` — frame synchronisation signal ``t`` due at ``due`` (monotonic s)
ASYNC      ``[name, value, ts]`` — async data; ``value`` is any msgpack value
CONTROL    ``[kind, data]`` — ``kind`` e.g. "epoch", "done", "stats", "error"; ``data`` a dict
=========  ==================================================================================

Hostile input (``docs/runtime.md``, "Security and failure model"): every handshake field is
type- and size-checked *before* anything is built from it (a HELLO whose nonce is the
integer 10**8 is refused, not turned into 100 MB of zeros): names are strings of at most
``MAX_NAME`` characters, PCs ints in ``[0, 2**31)``, the nonce exactly ``NONCE_BYTES`` bytes,
a MAC exactly ``MAC_BYTES``, ``want`` a small flat dict. A decoder's memory is bounded: its
buffer never grows past the preamble plus ``max_header`` (``memory_bound``), and a link
decodes its handshake with ``HANDSHAKE_MAX_HEADER`` (4 KiB), so a peer that has not proved
the secret can make it hold at most a few KiB.

Errors: malformed input raises :class:`~rpv_async.ProtocolError` with a message that says what
was wrong (bad magic, unknown kind, oversized header, truncated message, undecodable header);
a frame that disagrees with its edge raises :class:`~rpv_async.FrameMismatchError`. After an
error the decoder is poisoned: the connection must be closed.
"""

from __future__ import annotations

import enum
import struct
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import msgpack

from rpv_async._exceptions import FrameMismatchError, ProtocolError

__all__ = [
    "FLAG_INCOMPLETE",
    "FLAG_SHM",
    "HANDSHAKE_MAX_HEADER",
    "MAC_BYTES",
    "MAGIC",
    "MAX_NAME",
    "MAX_HEADER",
    "NONCE_BYTES",
    "PREAMBLE",
    "VERSION",
    "AsyncMessage",
    "Challenge",
    "Control",
    "Credit",
    "Decoder",
    "Event",
    "FrameHeader",
    "FrameSpec",
    "Fss",
    "Hello",
    "Kind",
    "Proof",
    "Welcome",
    "describe",
    "encode_async",
    "encode_challenge",
    "encode_control",
    "encode_credit",
    "encode_frame_header",
    "encode_fss",
    "encode_hello",
    "encode_proof",
    "encode_welcome",
]

MAGIC = b"RV"
VERSION = 1
#: Largest header a decoder accepts unless told otherwise (async values ride in headers).
MAX_HEADER = 1 << 20
#: Largest header accepted while a connection authenticates (a HELLO is ~150 bytes).
HANDSHAKE_MAX_HEADER = 4096
#: Handshake field sizes: nonces and HMAC-SHA256 MACs are exactly this long.
NONCE_BYTES = 16
MAC_BYTES = 32
#: Longest cluster, output, input, kind or dtype name in a handshake.
MAX_NAME = 256
_MAX_PC = 1 << 31
_MAX_WANT_KEYS = 16
_MAX_WANT_LIST = 32
_PRE = struct.Struct("<2sBBII")
PREAMBLE = _PRE.size  # 12 bytes
_READ_WINDOW = 4096

#: The frame is a partial / fallback result (incomplete-data mode); consumers may check.
FLAG_INCOMPLETE = 0x1
#: The frame is a shared-memory descriptor: no payload follows, the data is in buffer ``index``.
FLAG_SHM = 0x2


class Kind(enum.IntEnum):
    """Message kinds; the numeric values are part of the protocol."""

    HELLO = 1
    CHALLENGE = 2
    PROOF = 3
    WELCOME = 4
    FRAME = 5
    CREDIT = 6
    FSS = 7
    ASYNC = 8
    CONTROL = 9


class ControlKind(enum.StrEnum):
    """The kinds of CONTROL message the runtime sends (``Control.kind``). A ``StrEnum``: on
    the wire each is its string, and a decoded kind (a plain ``str``) looks one up."""

    READY = "ready"  # a node is connected and warmed up (to the sync PC; NTP probe t0)
    CLOCK = "clock"  # the sync PC's answer to the probe
    EPOCH = "epoch"  # FSS 0's due time (and a restarted node's join FSS)
    REJOINED = "rejoined"  # a lost optional node is back from a frame on
    SKIP = "skip"  # a producer will never send a frame
    DONE = "done"  # a node's last due frame is judged (its summary)
    FINISH = "finish"  # every node is done: the run ends
    FAILED = "failed"  # a node failed (to the sync PC)
    ABORT = "abort"  # the sync PC: the run fails with that node's reason
    STALLED = "stalled"  # an optional peer went silent (to the sync PC)
    RESUMED = "resumed"  # ... and spoke again
    HB = "hb"  # heartbeat (liveness)
    REFUSED = "refused"  # a link was refused (channel layer)


_KINDS = {k.value: k for k in Kind}
_ALL_KINDS = frozenset(Kind)
_FRAME = int(Kind.FRAME)
_CREDIT = int(Kind.CREDIT)
_unpack_pre = _PRE.unpack_from
_unpackb = msgpack.unpackb


@dataclass(frozen=True)
class FrameSpec:
    """What an edge declares about its frames: shape, dtype and therefore size in bytes."""

    shape: tuple[int, ...]
    dtype: str
    nbytes: int

    @classmethod
    def of(cls, shape: Sequence[int], dtype: str) -> FrameSpec:
        import numpy as np

        dt = np.dtype(dtype)
        shape_t = tuple(int(s) for s in shape)
        n = dt.itemsize
        for s in shape_t:
            n *= s
        # dtype.str ("|u1", "<f4") is the canonical, byte-order-explicit spelling on the wire.
        return cls(shape_t, dt.str, n)

    def __str__(self) -> str:
        return describe(self.shape, self.dtype)


def describe(shape: Sequence[int], dtype: str) -> str:
    """``(240, 320, 2), "uint8"`` → ``"240x320x2 uint8"`` (the form errors use)."""
    import numpy as np

    name = str(dtype)[:MAX_NAME]
    try:  # numpy parses dtype strings with ast: any exception may come out of a bad one
        if type(dtype) is str and len(dtype) <= MAX_NAME:
            name = np.dtype(dtype).name
    except Exception:
        pass
    return f"{'x'.join(str(s) for s in shape) or 'scalar'} {name}"


# --------------------------------------------------------------------------- events


@dataclass(slots=True)
class Hello:
    cluster: str
    pc: int
    nonce: bytes
    want: dict[str, Any]


@dataclass(slots=True)
class Challenge:
    cluster: str
    pc: int
    nonce: bytes
    mac: bytes


@dataclass(slots=True)
class Proof:
    mac: bytes


@dataclass(slots=True)
class Welcome:
    info: dict[str, Any]


@dataclass(slots=True)
class FrameHeader:
    """A FRAME message. ``payload`` is the filled destination (None for an SHM descriptor)."""

    frame: int
    capture_ts: float
    hops: list[tuple[int, float]]
    flags: int
    shape: tuple[int, ...]
    dtype: str
    index: int
    sent_ts: float
    payload_len: int
    payload: memoryview | None = field(default=None, repr=False)


@dataclass(slots=True)
class Credit:
    index: int


@dataclass(slots=True)
class Fss:
    t: int
    due: float


@dataclass(slots=True)
class AsyncMessage:
    name: str
    value: Any
    ts: float


@dataclass(slots=True)
class Control:
    kind: str
    data: dict[str, Any]


Event = Hello | Challenge | Proof | Welcome | FrameHeader | Credit | Fss | AsyncMessage | Control


# --------------------------------------------------------------------------- encoding

class _Packers(threading.local):
    """One reusable msgpack Packer per thread (``msgpack.packb`` builds a new Packer on
    every call, which costs more than packing a frame header; a Packer is not
    thread-safe, and async values may be encoded on a worker thread)."""

    def __init__(self) -> None:
        self.pack = msgpack.Packer(autoreset=True).pack


_packers = _Packers()


def _packb(obj: Any) -> bytes:
    return _packers.pack(obj)  # type: ignore[no-any-return]


def _message(kind: Kind, header: Any, payload_len: int = 0) -> bytes:
    body = _packb(header)
    return _PRE.pack(MAGIC, VERSION, kind, len(body), payload_len) + body


def encode_hello(cluster: str, pc: int, nonce: bytes, want: dict[str, Any]) -> bytes:
    return _message(Kind.HELLO, [cluster, pc, nonce, want])


def encode_challenge(cluster: str, pc: int, nonce: bytes, mac: bytes) -> bytes:
    return _message(Kind.CHALLENGE, [cluster, pc, nonce, mac])


def encode_proof(mac: bytes) -> bytes:
    return _message(Kind.PROOF, [mac])


def encode_welcome(info: dict[str, Any]) -> bytes:
    return _message(Kind.WELCOME, [info])


def encode_frame_header(
    frame: int,
    capture_ts: float,
    hops: Sequence[tuple[int, float]],
    flags: int,
    shape: Sequence[int],
    dtype: str,
    index: int,
    sent_ts: float,
    payload_len: int,
) -> bytes:
    """Preamble + header of a FRAME; the caller sends the payload (``payload_len`` bytes)
    right after it, or nothing when ``flags & FLAG_SHM``."""
    body = _packb([frame, capture_ts, hops, flags, shape, dtype, index, sent_ts])
    return _PRE.pack(MAGIC, VERSION, Kind.FRAME, len(body), payload_len) + body


def encode_credit(index: int) -> bytes:
    return _message(Kind.CREDIT, [index])


def encode_fss(t: int, due: float) -> bytes:
    return _message(Kind.FSS, [t, due])


def encode_async(name: str, value: Any, ts: float) -> bytes:
    return _message(Kind.ASYNC, [name, value, ts])


def encode_control(kind: str, data: dict[str, Any] | None = None) -> bytes:
    return _message(Kind.CONTROL, [kind, data or {}])


# --------------------------------------------------------------------------- decoding

PayloadTarget = Callable[[FrameHeader], memoryview]


def _bad(reason: str, edge: str | None) -> ProtocolError:
    return ProtocolError(reason, edge=edge)


class Decoder:
    """Incremental decoder: feed it bytes, get :data:`Event` objects back.

    Two ways to feed it:

    * ``feed(data)`` copies ``data`` in and returns the events it completed (tests, simple use);
    * zero-copy: ``buf = get_buffer()``, read up to ``len(buf)`` bytes into ``buf``, then
      ``events = buffer_updated(n)``. While a FRAME payload is being received, ``get_buffer``
      returns the *rest of the payload destination* (from ``payload_target``), so payload
      bytes land in their final buffer; only bytes that arrived in the same read as the
      header (at most the small internal buffer) are copied.

    ``expect`` (a :class:`FrameSpec`) is the edge's declaration: a FRAME with another shape,
    dtype or payload size raises :class:`FrameMismatchError`; ``buffers`` bounds the buffer
    index. Without ``expect`` no FRAME is accepted (a connection before its handshake).
    ``allowed`` restricts the kinds accepted (e.g. only the handshake kinds at first).
    """

    def __init__(
        self,
        *,
        max_header: int = MAX_HEADER,
        edge: str | None = None,
        buffer_size: int = 1 << 16,
    ) -> None:
        self.max_header = max_header
        self.edge = edge
        self.expect: FrameSpec | None = None
        self.buffers = 0
        self.payload_target: PayloadTarget | None = None
        self.allowed: frozenset[Kind] = _ALL_KINDS
        self._buf = bytearray(max(buffer_size, PREAMBLE + 64))
        self._view = memoryview(self._buf)
        self._start = 0
        self._end = 0
        self._dst: memoryview | None = None
        self._got = 0
        self._pending: FrameHeader | None = None
        self._need = 0  # bytes from _start the message being parsed needs
        self._error: ProtocolError | None = None
        #: Total bytes consumed (statistics).
        self.bytes_in = 0

    # -- feeding ------------------------------------------------------------------------

    def get_buffer(self) -> memoryview:
        """A writable, non-empty memoryview where the next received bytes must go."""
        if self._error is not None:
            raise self._error
        if self._dst is not None:
            return self._dst[self._got :]
        if self._end == len(self._buf):
            self._compact()
        # Between payloads read at most a small window: a read that also grabs the start of
        # the next payload costs a copy of those bytes, so keep that copy small.
        stop = max(self._end + _READ_WINDOW, self._start + self._need)
        return self._view[self._end : stop]

    def buffer_updated(self, nbytes: int) -> list[Event]:
        """``nbytes`` were written at the start of the last :meth:`get_buffer` view."""
        if self._error is not None:
            raise self._error
        self.bytes_in += nbytes
        try:
            if self._dst is not None:
                self._got += nbytes
                if self._got < len(self._dst):
                    return []
                pending = self._pending
                assert pending is not None
                pending.payload = self._dst
                self._dst = None
                self._pending = None
                if self._start == self._end:  # the usual case: the read ended with the frame
                    self._start = self._end = 0
                    return [pending]
                events: list[Event] = [pending]
                events.extend(self._parse())
                return events
            self._end += nbytes
            return self._parse()
        except ProtocolError as exc:
            self._error = exc
            raise

    def feed(self, data: bytes | bytearray | memoryview) -> list[Event]:
        """Copy ``data`` through the decoder; return every event it completed."""
        src = memoryview(data).cast("B")
        events: list[Event] = []
        while len(src):
            buf = self.get_buffer()
            n = min(len(buf), len(src))
            buf[:n] = src[:n]
            src = src[n:]
            events.extend(self.buffer_updated(n))
        return events

    def eof(self) -> None:
        """The stream ended; raise :class:`ProtocolError` if it ended inside a message."""
        if self._error is not None:
            return
        if self._dst is not None:
            raise _bad(
                f"connection closed mid-message: truncated FRAME payload "
                f"({self._got} of {len(self._dst)} bytes)",
                self.edge,
            )
        left = self._end - self._start
        if left:
            raise _bad(f"connection closed mid-message: {left} bytes of an incomplete "
                       f"message", self.edge)

    @property
    def idle(self) -> bool:
        """True between messages (nothing partial buffered)."""
        return self._dst is None and self._end == self._start

    def pending_bytes(self) -> int:
        """Bytes of the FRAME payload now being received that have not arrived yet (0
        between payloads). Nothing can complete before they do, so a transport may wait
        until that many are readable instead of waking for every segment (TCP:
        ``SO_RCVLOWAT``); the stream cannot stall on it, the sender has announced them."""
        dst = self._dst
        return 0 if dst is None else len(dst) - self._got

    # -- internals ----------------------------------------------------------------------

    def _compact(self) -> None:
        n = self._end - self._start
        if self._start == 0:
            # Full without a complete header: _parse grows for big headers, so this is a
            # safety net only (growth stays bounded by max_header).
            self._grow(2 * len(self._buf))
            return
        self._view[:n] = self._view[self._start : self._end]
        self._start = 0
        self._end = n

    def _parse(self) -> list[Event]:
        # The hot path (every message passes here): locals instead of attributes, the
        # preamble checked in one comparison, FRAME and CREDIT decoded inline; anything
        # unusual goes to _reject / _event, which say exactly what was wrong.
        events: list[Event] = []
        buf = self._buf
        view = self._view
        start = self._start
        end = self._end
        allowed = self.allowed
        while end - start >= PREAMBLE:
            magic, version, kind_no, hlen, plen = _unpack_pre(buf, start)
            if (magic != MAGIC or version != VERSION or kind_no not in allowed
                    or hlen > self.max_header):
                self._start = start
                raise self._reject(buf, start)
            if plen:
                self._check_payload_len(_KINDS[kind_no], plen)
            hstart = start + PREAMBLE
            hend = hstart + hlen
            if hend > end:
                self._need = PREAMBLE + hlen
                if PREAMBLE + hlen > len(buf):
                    self._start = start
                    self._grow(PREAMBLE + hlen)
                    return events
                break
            self._need = 0
            try:
                # FRAME headers decode to tuples (cheaper; shape compares as a tuple).
                header = _unpackb(view[hstart:hend], use_list=kind_no != _FRAME)
            except Exception as exc:  # msgpack raises several unrelated types
                name = _KINDS[kind_no].name
                raise _bad(f"undecodable {name} header ({type(exc).__name__}: {exc})",
                           self.edge) from exc
            start = hend
            event: Event
            if kind_no == _FRAME:
                try:
                    event = self._frame(header, plen)
                except (TypeError, ValueError) as exc:
                    raise _bad(f"malformed FRAME header {header!r:.80}: {exc}",
                               self.edge) from exc
                if plen:
                    dst = self._target(event)
                    take = end - start
                    if take > plen:
                        take = plen
                    if take:
                        # Only bytes that came in the same read as the header (at most
                        # the small read window) are copied; the rest lands in dst.
                        dst[:take] = view[start : start + take]
                        start += take
                    if take < plen:
                        self._dst, self._got, self._pending = dst, take, event
                        break
                    event.payload = dst
            elif kind_no == _CREDIT and type(header) is list and len(header) == 1:
                index = header[0]
                if type(index) is not int or not 0 <= index < max(self.buffers, 1):
                    raise _bad(f"CREDIT for buffer {index!r} (the edge has {self.buffers})",
                               self.edge)
                event = Credit(index)
            else:
                event = self._event(_KINDS[kind_no], header, plen)
            events.append(event)
        if start == end:
            start = end = 0
        self._start = start
        self._end = end
        return events

    def _reject(self, buf: bytearray, start: int) -> ProtocolError:
        """The specific error for a preamble that failed the fast check in ``_parse``."""
        magic, version, kind_no, hlen, _ = _unpack_pre(buf, start)
        if magic != MAGIC:
            return _bad(f"bad magic {bytes(buf[start:start + 2])!r} (expected {MAGIC!r}): "
                        "garbage or not an rpv peer", self.edge)
        if version != VERSION:
            return _bad(f"unsupported protocol version {version} (this side speaks "
                        f"{VERSION})", self.edge)
        kind = _KINDS.get(kind_no)
        if kind is None:
            return _bad(f"unknown message kind {kind_no}", self.edge)
        if kind not in self.allowed:
            return _bad(f"unexpected {kind.name} message at this point of the connection",
                        self.edge)
        return _bad(f"oversized {kind.name} header: {hlen} bytes (limit {self.max_header})",
                    self.edge)

    @property
    def memory_bound(self) -> int:
        """The most bytes this decoder's buffer can ever hold (payloads go to their
        destination, not here): the initial buffer or one preamble + ``max_header``."""
        return max(len(self._buf), PREAMBLE + self.max_header)

    def reserve(self, size: int) -> None:
        """Grow the buffer to ``size`` bytes now (a link that finished its handshake goes
        from the small handshake buffer to the full one)."""
        if size > len(self._buf):
            self._grow(size)

    def release(self) -> None:
        """The connection is gone: drop the buffer now (a closed link may wait for the
        cyclic collector, its buffer need not), and refuse further use."""
        if self._error is None:
            self._error = ProtocolError("decoder released (connection closed)",
                                        edge=self.edge)
        self._buf = bytearray(0)
        self._view = memoryview(self._buf)
        self._start = self._end = 0
        self._dst = None
        self._pending = None

    def _grow(self, size: int) -> None:
        n = self._end - self._start
        # Doubling is capped at the bound: a header may be max_header bytes, never more.
        new = bytearray(max(size, min(2 * len(self._buf), PREAMBLE + self.max_header)))
        new[:n] = self._view[self._start : self._end]
        self._buf = new
        self._view = memoryview(new)
        self._start, self._end = 0, n

    def _check_payload_len(self, kind: Kind, plen: int) -> None:
        if kind is not Kind.FRAME:
            raise _bad(f"{kind.name} message with a {plen}-byte payload (only FRAME has one)",
                       self.edge)
        spec = self.expect
        if spec is None:
            raise _bad("FRAME before the handshake completed", self.edge)
        if plen != spec.nbytes:
            if plen > spec.nbytes:
                raise FrameMismatchError(edge=self.edge, expected=f"{spec} ({spec.nbytes} bytes)",
                                         actual=f"oversized payload of {plen} bytes")
            raise FrameMismatchError(edge=self.edge, expected=f"{spec} ({spec.nbytes} bytes)",
                                     actual=f"payload of {plen} bytes")

    def _target(self, event: FrameHeader) -> memoryview:
        if self.payload_target is None:
            return memoryview(bytearray(event.payload_len))
        dst = self.payload_target(event)
        if len(dst) != event.payload_len:
            raise _bad(f"payload destination has {len(dst)} bytes, frame has "
                       f"{event.payload_len}", self.edge)
        return dst

    def _event(self, kind: Kind, h: Any, plen: int) -> Event:
        try:
            if kind is Kind.FRAME:
                return self._frame(h, plen)
            if kind is Kind.CREDIT:
                (index,) = h
                if not isinstance(index, int) or not 0 <= index < max(self.buffers, 1):
                    raise _bad(f"CREDIT for buffer {index!r} (the edge has {self.buffers})",
                               self.edge)
                return Credit(index)
            if kind is Kind.FSS:
                t, due = h
                return Fss(_int(t, "FSS number"), _time(due, "FSS due time"))
            if kind is Kind.ASYNC:
                name, value, ts = h
                return AsyncMessage(_name(name, "async output"), value, _time(ts, "timestamp"))
            if kind is Kind.CONTROL:
                ckind, data = h
                if not isinstance(ckind, str) or not isinstance(data, dict):
                    raise TypeError("CONTROL wants [str, dict]")
                return Control(_name(ckind, "control kind"), data)
            if kind is Kind.HELLO:
                cluster, pc, nonce, want = h
                return Hello(_name(cluster, "cluster"), _pc(pc), _blob(nonce, NONCE_BYTES,
                             "nonce"), _want(want))
            if kind is Kind.CHALLENGE:
                cluster, pc, nonce, mac = h
                return Challenge(_name(cluster, "cluster"), _pc(pc),
                                 _blob(nonce, NONCE_BYTES, "nonce"),
                                 _blob(mac, MAC_BYTES, "mac"))
            if kind is Kind.PROOF:
                (mac,) = h
                return Proof(_blob(mac, MAC_BYTES, "mac"))
            (info,) = h  # WELCOME
            if not isinstance(info, dict):
                raise TypeError("WELCOME info must be a dict")
            return Welcome(info)
        except ProtocolError:
            raise
        except (TypeError, ValueError) as exc:
            raise _bad(f"malformed {kind.name} header {h!r:.80}: {exc}", self.edge) from exc

    def _frame(self, h: Any, plen: int) -> FrameHeader:
        # The hot path: one call per frame, so checks are direct and conversions minimal.
        frame, capture_ts, hops, flags, shape, dtype, index, sent_ts = h
        spec = self.expect
        if spec is None:
            raise _bad("FRAME before the handshake completed", self.edge)
        if shape != spec.shape or dtype != spec.dtype:
            raise FrameMismatchError(edge=self.edge, expected=str(spec),
                                     actual=describe(tuple(shape), str(dtype)))
        if type(frame) is not int or type(flags) is not int or type(index) is not int:
            raise TypeError("frame, flags and index must be integers")
        for hop in hops:
            if len(hop) != 2:
                raise TypeError(f"a hop is (pc, timestamp), got {hop!r}")
        if not 0 <= index < self.buffers:
            raise _bad(f"FRAME {frame} names buffer {index} (the edge has "
                       f"{self.buffers})", self.edge)
        if flags & FLAG_SHM:
            if plen:
                raise _bad("shared-memory FRAME descriptor with a payload", self.edge)
        elif plen != spec.nbytes:
            raise FrameMismatchError(edge=self.edge, expected=f"{spec} ({spec.nbytes} bytes)",
                                     actual=f"payload of {plen} bytes")
        return FrameHeader(frame, float(capture_ts), list(hops), flags, shape, dtype, index,
                           float(sent_ts), plen)


# --------------------------------------------------------------------------- field checks
# Each checks the type first and the size second, and builds nothing before both passed:
# ``bytes(x)`` of an int allocates x bytes, ``int(s)`` of "²" raises, ``str(x)`` of a deep
# structure walks it. Their TypeError/ValueError becomes the header's ProtocolError.


def _int(value: Any, what: str) -> int:
    if type(value) is not int:
        raise TypeError(f"{what} must be an integer, not {type(value).__name__}")
    return value


def _time(value: Any, what: str) -> float:
    if type(value) is not float and type(value) is not int:
        raise TypeError(f"{what} must be a number, not {type(value).__name__}")
    return float(value)


def _pc(value: Any) -> int:
    if type(value) is not int or not 0 <= value < _MAX_PC:
        raise TypeError(f"pc must be an integer in [0, 2**31), not {_brief(value)}")
    return value


def _name(value: Any, what: str) -> str:
    if type(value) is not str or len(value) > MAX_NAME:
        raise TypeError(f"{what} must be a string of at most {MAX_NAME} characters, "
                        f"not {_brief(value)}")
    return value


def _blob(value: Any, size: int, what: str) -> bytes:
    if type(value) is not bytes or len(value) != size:
        raise TypeError(f"{what} must be {size} bytes, not {_brief(value)}")
    return value


def _want(value: Any) -> dict[str, Any]:
    """A HELLO's request: a flat dict of short scalars (``shape`` a short list of ints)."""
    if type(value) is not dict or len(value) > _MAX_WANT_KEYS:
        raise TypeError(f"want must be a dict of at most {_MAX_WANT_KEYS} entries, "
                        f"not {_brief(value)}")
    for key, item in value.items():
        _name(key, "a want key")
        if type(item) is list:
            if len(item) > _MAX_WANT_LIST or any(type(i) is not int for i in item):
                raise TypeError(f"want[{key!r}] must be at most {_MAX_WANT_LIST} integers")
        elif type(item) is str:
            _name(item, f"want[{key!r}]")
        elif item is not None and type(item) not in (int, float, bool):
            raise TypeError(f"want[{key!r}] must be a scalar, not {type(item).__name__}")
    return value


def _brief(value: Any) -> str:
    """What a bad field was, without printing (or walking) a huge value."""
    size = len(value) if isinstance(value, str | bytes | list | dict) else None
    if size is not None:
        return f"a {type(value).__name__} of length {size}"
    if type(value) is int:
        return f"the integer {value}" if abs(value) < 10**12 else "a huge integer"
    return f"a {type(value).__name__}"

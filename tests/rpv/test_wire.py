"""The sans-I/O wire codec and the handshake MACs: pure unit tests, no I/O."""

from __future__ import annotations

import random
import struct

import msgpack
import pytest

from rpv_async import FrameMismatchError, HandshakeError, ProtocolError
from rpv_async.wire import (
    FLAG_INCOMPLETE,
    FLAG_SHM,
    PREAMBLE,
    AsyncMessage,
    Challenge,
    Control,
    Credit,
    Decoder,
    FrameHeader,
    FrameSpec,
    Fss,
    Hello,
    Kind,
    Proof,
    Welcome,
    client_mac,
    encode_async,
    encode_challenge,
    encode_control,
    encode_credit,
    encode_frame_header,
    encode_fss,
    encode_hello,
    encode_proof,
    encode_welcome,
    load_secret,
    server_mac,
    verify,
)

SPEC = FrameSpec.of((240, 320, 2), "uint8")


def _decoder(buffers: int = 3) -> Decoder:
    d = Decoder(edge="1.out->2.in")
    d.expect = SPEC
    d.buffers = buffers
    return d


def _frame(t: int, payload: bytes, *, index: int = 1, flags: int = 0,
           shape: tuple[int, ...] = SPEC.shape, dtype: str = SPEC.dtype) -> bytes:
    head = encode_frame_header(t, 10.5 + t, [(1, 10.0), (2, 10.25)], flags, shape, dtype,
                               index, 11.0, len(payload))
    return head + payload


def test_every_kind_round_trips() -> None:
    d = _decoder()
    d.buffers = 8
    stream = b"".join([
        encode_hello("c", 3, b"n" * 16, {"kind": "frames", "output": "out"}),
        encode_challenge("c", 1, b"m" * 16, b"x" * 32),
        encode_proof(b"y" * 32),
        encode_welcome({"mode": "shm", "buffers": 3}),
        encode_credit(7),
        encode_fss(10_000, 333.25),
        encode_async("pos", {"xyz": [1.5, 2.0]}, 5.0),
        encode_control("done", {"frames": 300}),
    ])
    events = d.feed(stream)
    assert events == [
        Hello("c", 3, b"n" * 16, {"kind": "frames", "output": "out"}),
        Challenge("c", 1, b"m" * 16, b"x" * 32),
        Proof(b"y" * 32),
        Welcome({"mode": "shm", "buffers": 3}),
        Credit(7),
        Fss(10_000, 333.25),
        AsyncMessage("pos", {"xyz": [1.5, 2.0]}, 5.0),
        Control("done", {"frames": 300}),
    ]
    assert d.idle


def test_frame_with_payload_split_at_random_points_arrives_intact() -> None:
    rng = random.Random(3)
    payloads = [bytes(rng.getrandbits(8) for _ in range(64)) * (SPEC.nbytes // 64)
                for _ in range(3)]
    stream = b"".join(_frame(t, p, index=t) for t, p in enumerate(payloads))
    stream += encode_credit(2) + _frame(9, b"", index=0, flags=FLAG_SHM)
    d = _decoder()
    events = []
    pos = 0
    while pos < len(stream):
        n = rng.choice([1, 7, 12, 13, 500, 70_000, 200_000])
        events.extend(d.feed(stream[pos:pos + n]))
        pos += n
    frames = [e for e in events if isinstance(e, FrameHeader)]
    assert [f.frame for f in frames] == [0, 1, 2, 9]
    for f, p in zip(frames[:3], payloads, strict=True):
        assert f.payload is not None and bytes(f.payload) == p
        assert f.hops == [(1, 10.0), (2, 10.25)] and f.capture_ts == 10.5 + f.frame
    assert frames[3].payload is None and frames[3].flags == FLAG_SHM
    assert Credit(2) in events


def test_zero_copy_payload_lands_in_the_target_buffer() -> None:
    target = bytearray(SPEC.nbytes)
    d = _decoder()
    d.payload_target = lambda h: memoryview(target)
    payload = bytes(range(256)) * (SPEC.nbytes // 256)
    msg = _frame(4, payload, flags=FLAG_INCOMPLETE)
    # A transport reading 4 KiB at a time into whatever get_buffer hands out:
    events = []
    src = memoryview(msg)
    direct = 0
    while len(src):
        buf = d.get_buffer()
        if buf.obj is target:
            direct += min(len(buf), len(src))
        n = min(len(buf), len(src), 4096)
        buf[:n] = src[:n]
        src = src[n:]
        events.extend(d.buffer_updated(n))
    (ev,) = events
    assert isinstance(ev, FrameHeader) and ev.flags == FLAG_INCOMPLETE
    assert bytes(target) == payload
    # All but the bytes that shared a read with the header went straight to the target.
    assert direct >= SPEC.nbytes - 4096


def test_frame_mismatch_names_edge_expected_and_actual() -> None:
    d = _decoder()
    with pytest.raises(FrameMismatchError) as info:
        d.feed(_frame(0, b"", shape=(480, 640, 2), flags=FLAG_SHM))
    assert info.value.edge == "1.out->2.in"
    assert info.value.expected == "240x320x2 uint8"
    assert info.value.actual == "480x640x2 uint8"
    assert str(info.value) == "edge 1.out->2.in: expected 240x320x2 uint8, got 480x640x2 uint8"
    with pytest.raises(FrameMismatchError, match="float32"):
        _decoder().feed(_frame(0, b"", dtype="<f4", flags=FLAG_SHM))


def test_oversized_payload_is_refused_from_the_preamble_alone() -> None:
    d = _decoder()
    big = struct.pack("<2sBBII", b"RV", 1, Kind.FRAME, 10, SPEC.nbytes + 1)
    with pytest.raises(FrameMismatchError, match="oversized payload"):
        d.feed(big)  # no header bytes needed to decide


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"GET / HTTP/1.1\r\n\r\n", "bad magic"),
        (struct.pack("<2sBBII", b"RV", 9, 5, 0, 0), "unsupported protocol version 9"),
        (struct.pack("<2sBBII", b"RV", 1, 77, 0, 0), "unknown message kind 77"),
        (struct.pack("<2sBBII", b"RV", 1, Kind.FSS, (1 << 20) + 1, 0), "oversized FSS header"),
        (struct.pack("<2sBBII", b"RV", 1, Kind.FSS, 2, 5), "FSS message with a 5-byte payload"),
        (struct.pack("<2sBBII", b"RV", 1, Kind.FSS, 1, 0) + b"\xc1", "undecodable FSS"),
        (struct.pack("<2sBBII", b"RV", 1, Kind.FSS, 2, 0) + msgpack.packb([1]),
         "malformed FSS header"),
        (encode_credit(3), "CREDIT for buffer 3"),
        (_frame(0, b"", index=3, flags=FLAG_SHM), "names buffer 3"),
        (_frame(0, b"", flags=FLAG_SHM), None),
    ],
)
def test_garbage_raises_a_specific_protocol_error(data: bytes, message: str | None) -> None:
    d = _decoder()
    if message is None:
        assert len(d.feed(data)) == 1  # control case: well-formed input passes
        return
    with pytest.raises(ProtocolError, match=message):
        d.feed(data)
    with pytest.raises(ProtocolError):  # poisoned: the connection must be closed
        d.get_buffer()


def test_frame_before_handshake_and_disallowed_kinds_are_refused() -> None:
    d = Decoder()
    with pytest.raises(ProtocolError, match="before the handshake"):
        d.feed(_frame(0, b"", flags=FLAG_SHM))
    d = Decoder()
    d.allowed = frozenset({Kind.HELLO})
    with pytest.raises(ProtocolError, match="unexpected FSS"):
        d.feed(encode_fss(0, 0.0))


def test_truncated_stream_is_reported_at_eof() -> None:
    d = _decoder()
    msg = _frame(1, bytes(SPEC.nbytes))
    d.feed(msg[: PREAMBLE + 5])
    with pytest.raises(ProtocolError, match="closed mid-message"):
        d.eof()
    d = _decoder()
    d.feed(msg[:-10])
    with pytest.raises(ProtocolError, match=rf"truncated FRAME payload \({SPEC.nbytes - 10} of"):
        d.eof()
    d = _decoder()
    d.feed(encode_credit(1))
    d.eof()  # between messages: a clean end


def test_handshake_macs_bind_the_whole_transcript() -> None:
    args = ("cluster", 2, 1, b"a" * 16, b"b" * 16, {"kind": "frames", "output": "out"})
    mac = client_mac(b"secret", *args)
    assert verify(client_mac(b"secret", *args), mac)
    assert not verify(client_mac(b"wrong", *args), mac)
    assert not verify(server_mac(b"secret", *args), mac)  # roles are distinct
    for i, changed in enumerate(["other", 3, 4, b"c" * 16, b"d" * 16, {"kind": "async"}]):
        altered = list(args)
        altered[i] = changed
        assert not verify(client_mac(b"secret", *altered), mac), f"field {i} not bound"


def test_load_secret_from_file_then_env(tmp_path, monkeypatch) -> None:
    f = tmp_path / "secret"
    f.write_bytes(b"  s3cret\n")
    monkeypatch.setenv("RPV_SECRET", "from-env")
    assert load_secret(f) == b"s3cret"
    assert load_secret() == b"from-env"
    monkeypatch.delenv("RPV_SECRET")
    with pytest.raises(HandshakeError, match="RPV_SECRET"):
        load_secret()
    (tmp_path / "empty").write_bytes(b"\n")
    with pytest.raises(HandshakeError, match="empty"):
        load_secret(tmp_path / "empty")


def test_a_greedy_reader_never_crosses_a_frame_boundary_and_pending_bytes_tracks_it() -> None:
    # A transport that always fills the whole get_buffer view (a socket with megabytes
    # queued): two frames and a credit back to back. During a payload the window is
    # exactly the rest of that payload (pending_bytes), so the next frame's header never
    # lands in the previous frame's buffer; between payloads only a small window is read.
    rng = random.Random(11)
    payloads = [rng.randbytes(SPEC.nbytes) for _ in range(2)]
    targets = {0: bytearray(SPEC.nbytes), 2: bytearray(SPEC.nbytes)}
    d = _decoder()
    d.payload_target = lambda h: memoryview(targets[h.index])
    stream = memoryview(_frame(5, payloads[0], index=0) + _frame(6, payloads[1], index=2)
                        + encode_credit(1))
    events: list[object] = []
    pendings: list[int] = []
    while len(stream):
        assert d.pending_bytes() == (len(d.get_buffer()) if d.pending_bytes() else 0)
        buf = d.get_buffer()
        n = min(len(buf), len(stream))
        buf[:n] = stream[:n]
        stream = stream[n:]
        events.extend(d.buffer_updated(n))
        pendings.append(d.pending_bytes())
    frames = [e for e in events if isinstance(e, FrameHeader)]
    assert [f.frame for f in frames] == [5, 6] and events[-1] == Credit(1)
    assert bytes(targets[0]) == payloads[0] and bytes(targets[2]) == payloads[1]
    # Header reads took at most the 4 KiB window: the rest of each payload was pending.
    big = [p for p in pendings if p]
    assert len(big) == 2 and all(SPEC.nbytes - 4096 <= p < SPEC.nbytes for p in big)
    assert d.pending_bytes() == 0 and d.idle


def test_credit_fast_path_checks_the_index_and_the_shape_of_the_header() -> None:
    d = _decoder(buffers=4)
    assert d.feed(encode_credit(3) + encode_credit(0)) == [Credit(3), Credit(0)]
    with pytest.raises(ProtocolError, match="CREDIT for buffer 4"):
        _decoder(buffers=4).feed(encode_credit(4))
    body = msgpack.packb([1, 2])
    bad = struct.pack("<2sBBII", b"RV", 1, int(Kind.CREDIT), len(body), 0) + body
    with pytest.raises(ProtocolError, match="malformed CREDIT"):
        _decoder(buffers=4).feed(bad)


def test_encoders_give_the_same_bytes_from_many_threads() -> None:
    # One msgpack Packer per thread: concurrent encoding must not interleave buffers.
    import threading

    expected = [encode_async(f"v{i}", {"k": list(range(i % 50))}, float(i)) for i in range(300)]
    results: list[list[bytes]] = [[] for _ in range(4)]

    def work(slot: int) -> None:
        for _ in range(5):
            results[slot].extend(encode_async(f"v{i}", {"k": list(range(i % 50))}, float(i))
                                 for i in range(300))

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(r == expected * 5 for r in results)

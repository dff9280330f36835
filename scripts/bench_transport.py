#!/usr/bin/env python
"""Benchmark the data plane between two processes: floor, channels, and the raw-socket ratio.

Sections (each a function returning a dict; ``SECTIONS`` maps names to them, so more can be
added, e.g. a whole-cluster section, and run with ``--only``):

* ``floor``   raw uvloop Unix-socket ping-pong of 64 bytes (one way = round trip / 2);
* ``memcpy``  numpy copy of each frame size (what a zero-copy hop avoids);
* ``channel`` through ``rpv_async.channel`` (Endpoint/OutputChannel/InputChannel): one-hop
  latency (``publish`` → the frame is readable in the consumer's coroutine, both stamped with
  CLOCK_MONOTONIC, which all processes of a host share) with one frame in flight, and
  sustained throughput with credits (every frame checked: none lost, in order), for 153,600-
  and 1,228,800-byte frames, same host (Unix socket + memfd) and TCP loopback;
* ``raw_tcp`` raw uvloop TCP streaming of the same frame sizes (the ratio's denominator).

The producer runs in a child process (this script with ``--child``); it prints ``READY addr``
when it listens (readiness is that line, never a sleep). Latencies are measured twice, with
both processes pinned to one CPU and to two CPUs (wake-ups across cores cost far more on a
VM), and compared with the floor of the same placement; same-host throughput runs
unpinned. TCP throughput stands for two machines, so by default (``--tcp-placement
two_cpus``) producer and consumer are pinned to different CPUs, for our channel and the raw
streamer alike (across machines they never share one; unpinned, the scheduler sometimes
stacks both on one CPU and either figure halves); each TCP trial is paired with a raw trial
just before or after it (alternately; ``--tcp-pairs``), so load drift hits both sides of a
ratio. Figures are medians of one run; on a shared 2-core machine
expect noise (the load average is recorded). Usage::

    python scripts/bench_transport.py [--json runs/bench/transport.json] [--quick]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

# numpy's OpenBLAS starts one spinning thread per core at import; on a 2-core machine that
# steals CPU from the loops being measured (we never call BLAS). Children inherit this.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

try:
    import uvloop
except ImportError:  # pragma: no cover - uvloop is a dependency on Linux
    uvloop = None  # type: ignore[assignment]

from _benchlib import save_json

from mocap._progress import Progress
from rpv_async.channel import Endpoint, FrameMeta, Link, LinkHandler

SIZES = {153_600: (240, 320, 2), 1_228_800: (480, 640, 4)}
SECRET = b"bench"
BUFFERS = 4


def _run(coro: Any) -> Any:
    if uvloop is not None:
        return uvloop.run(coro)
    return asyncio.run(coro)


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


# Where the two processes run during latency measurements. On this VM a wake-up across
# cores costs ~40 us and one on the same core ~5 us, so an unpinned run is bimodal; both
# placements are measured and each latency is compared with the floor of the same placement.
_ALL_CPUS = sorted(os.sched_getaffinity(0))
PLACEMENTS: dict[str, tuple[int, int]] = {"same_cpu": (_ALL_CPUS[0], _ALL_CPUS[0])}
if len(_ALL_CPUS) > 1:
    PLACEMENTS["two_cpus"] = (_ALL_CPUS[0], _ALL_CPUS[1])


def _place(child_pid: int, placement: str | None) -> None:
    """Pin this (main) thread and the child's main thread; None: let them run anywhere."""
    mine, theirs = ({*_ALL_CPUS}, {*_ALL_CPUS}) if placement is None else (
        {PLACEMENTS[placement][0]}, {PLACEMENTS[placement][1]})
    os.sched_setaffinity(0, mine)
    os.sched_setaffinity(child_pid, theirs)


# --------------------------------------------------------------------------- child side


class _EchoProtocol(asyncio.Protocol):
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.t = transport

    def data_received(self, data: bytes) -> None:
        self.t.write(data)  # type: ignore[attr-defined]


class _Streamer(asyncio.Protocol):
    """Writes ``count`` frames of ``size`` bytes as fast as flow control allows."""

    def __init__(self, size: int, count: int, done: asyncio.Future[None]) -> None:
        self.frame = bytes(size)
        self.left = count
        self.done = done
        self.paused = False

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.t = transport
        self._pump()

    def _pump(self) -> None:
        while self.left and not self.paused:
            self.t.write(self.frame)  # type: ignore[attr-defined]
            self.left -= 1
        if not self.left and not self.done.done():
            self.done.set_result(None)

    def pause_writing(self) -> None:
        self.paused = True

    def resume_writing(self) -> None:
        self.paused = False
        self._pump()

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.done.done():
            self.done.set_result(None)


def _stamp_views(arrays: list[Any]) -> list[Any]:
    """The first 8 bytes of each pool slot as one int64 (producer writes the frame number
    there, the consumer checks it): made once, so stamping costs ~0.1 us, not the ~1-3 us of
    reshaping and viewing every frame, which neither the raw baseline nor a transport pays."""
    return [a.reshape(-1)[:8].view(np.int64) for a in arrays]


class _ProducerHandler(LinkHandler):
    def __init__(self) -> None:
        self.commands: asyncio.Queue[tuple[Link, str, dict[str, Any]]] = asyncio.Queue()

    def on_control(self, link: Link, kind: str, data: dict[str, Any]) -> None:
        self.commands.put_nowait((link, kind, data))


async def _child_channel(via: str, size: int, where: str, buffers: int) -> None:
    shape = SIZES[size]
    handler = _ProducerHandler()
    ep = Endpoint(cluster="bench", pc=1, secret=SECRET, handler=handler)
    out = ep.add_output("out", shape, "uint8", buffers=buffers)
    if via == "unix":
        addr = await ep.listen_unix(where)
    else:
        host, port = await ep.listen_tcp("127.0.0.1", 0)
        addr = f"{host}:{port}"
    print("READY", addr, flush=True)
    stamps = _stamp_views(out.pool.arrays)
    frame_no = 0
    while True:
        link, kind, data = await handler.commands.get()
        if kind == "next":  # latency: one frame per request, the previous one released
            slot = out.try_acquire()
            assert slot is not None, "latency mode: a slot must be free"
            stamps[slot.index][0] = frame_no
            out.publish(slot, FrameMeta(frame_no, time.monotonic()))
            frame_no += 1
        elif kind == "stream":  # throughput: as fast as credits allow
            for t in range(int(data["count"])):
                slot = out.try_acquire() or await out.acquire()
                stamps[slot.index][0] = t  # the frame's first 8 bytes: its number
                out.publish(slot, FrameMeta(t, time.monotonic()))
        elif kind == "bye":
            break
    await ep.aclose()


async def _child_raw(kind: str, size: int, count: int, where: str) -> None:
    loop = asyncio.get_running_loop()
    done: asyncio.Future[None] = loop.create_future()
    if kind == "echo":
        server = await loop.create_unix_server(_EchoProtocol, where)
        print("READY", where, flush=True)
        await asyncio.get_running_loop().run_in_executor(None, sys.stdin.readline)
    else:
        server = await loop.create_server(lambda: _Streamer(size, count, done), "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        print("READY", f"127.0.0.1:{port}", flush=True)
        await done
        await asyncio.get_running_loop().run_in_executor(None, sys.stdin.readline)
    server.close()


def child_main(argv: list[str]) -> None:
    role = argv[0]
    if role == "channel":
        _run(_child_channel(argv[1], int(argv[2]), argv[3], int(argv[4])))
    else:
        _run(_child_raw(role, int(argv[1]), int(argv[2]), argv[3]))


# --------------------------------------------------------------------------- parent side


class _Child:
    """A producer process; ``address`` is what it printed after READY."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([sys.executable, __file__, "--child", *args],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline().split()
        if not line or line[0] != "READY":
            self.proc.kill()
            raise RuntimeError(f"child {args} did not start: {line}")
        self.address = line[1]

    def finish(self) -> None:
        try:
            if self.proc.stdin is not None:
                self.proc.stdin.write("\n")
                self.proc.stdin.close()
            self.proc.wait(timeout=10)
        except (subprocess.TimeoutExpired, BrokenPipeError):
            self.proc.kill()
            self.proc.wait()


def bench_floor(args: argparse.Namespace, tmp: str) -> dict[str, Any]:
    path = os.path.join(tmp, "echo.sock")
    child = _Child("echo", "64", "0", path)
    n = 2000 if args.quick else 10000

    async def run() -> dict[str, Any]:
        reader, writer = await asyncio.open_unix_connection(path)
        msg = bytes(64)
        out: dict[str, Any] = {}
        for placement in PLACEMENTS:
            _place(child.proc.pid, placement)
            rtts = []
            for i in range(n + 200):
                t0 = time.perf_counter()
                writer.write(msg)
                await reader.readexactly(64)
                if i >= 200:  # warm-up
                    rtts.append(time.perf_counter() - t0)
            one_way = [r / 2 * 1e6 for r in rtts]
            out[placement] = {"p50": _pct(one_way, 50), "p99": _pct(one_way, 99),
                              "samples": len(one_way)}
        _place(child.proc.pid, None)
        writer.close()
        return out

    try:
        per_placement = _run(run())
    finally:
        child.finish()
    return {"uds_pingpong_64B_one_way_us": per_placement}


def bench_memcpy(args: argparse.Namespace, tmp: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for size in SIZES:
        src = np.ones(size, np.uint8)
        dst = np.empty_like(src)
        times = []
        for _ in range(50 if args.quick else 300):
            t0 = time.perf_counter()
            np.copyto(dst, src)
            times.append((time.perf_counter() - t0) * 1e6)
        out[str(size)] = {"p50_us": _pct(times, 50)}
    return out


async def _consume(link: Link, mode: str, count: int) -> dict[str, Any]:
    inp = link.input
    assert inp is not None
    if mode == "latency":
        lat, lat_decode = [], []
        for i in range(count):
            link.send_control("next")
            frame = await inp.receive()
            now = time.monotonic()
            if i >= count // 10:  # warm-up
                lat.append((now - frame.sent_ts) * 1e6)
                lat_decode.append((frame.arrival - frame.sent_ts) * 1e6)
            frame.release()
        return {"hop_latency_us": {"p50": _pct(lat, 50), "p99": _pct(lat, 99)},
                "hop_latency_at_decode_us": {"p50": _pct(lat_decode, 50)}}
    stamps = _stamp_views(inp.pool.arrays)  # the memory frame.array views, per slot
    link.send_control("stream", {"count": count})
    t_first = 0.0
    lost = 0
    for t in range(count):
        frame = await inp.receive()
        if t == 0:
            t_first = time.monotonic()
        stamp = int(stamps[frame.index][0])
        if frame.frame != t or stamp != t:
            lost += 1
        frame.release()
    elapsed = time.monotonic() - t_first
    return {"frames_per_s": (count - 1) / elapsed, "frames": count, "lost_or_out_of_order": lost,
            "MB_per_s": (count - 1) * inp.spec.nbytes / elapsed / 1e6,
            "peak_queue": inp.statistics()["peak"]}


async def _throughput(link: Link, n: int, trials_wanted: int, *, size: int | None = None,
                      pin: str | None = None) -> dict[str, Any]:
    """Sustained-throughput trials of ``n`` frames; with ``size`` (TCP) each channel trial
    is paired with a raw trial of the same frames, alternately before and after it, so load
    drift on this shared machine hits both sides of each ratio alike."""
    trials, ratios, raws = [], [], []
    for i in range(trials_wanted):
        if size is not None and i % 2:
            raws.append(await _raw_stream_trial(size, n, pin))
        trials.append(await _consume(link, "stream", n))
        if size is not None:
            if not i % 2:
                raws.append(await _raw_stream_trial(size, n, pin))
            ratios.append(trials[-1]["frames_per_s"] / raws[-1])
    res: dict[str, Any] = {}
    if ratios:
        res["paired_ratio_vs_raw_tcp"] = statistics.median(ratios)
        res["paired_ratios"] = ratios
        res["paired_raw_frames_per_s"] = raws
    best = sorted(trials, key=lambda r: r["frames_per_s"])[len(trials) // 2]
    res.update(best)  # the median trial
    res["trials_frames_per_s"] = [r["frames_per_s"] for r in trials]
    res["lost_or_out_of_order"] = sum(r["lost_or_out_of_order"] for r in trials)
    return res


async def _channel_round(args: argparse.Namespace, child: _Child, via: str, size: int,
                         lat_frames: int, throughput: bool) -> dict[str, Any]:
    """One producer process: hop latency per placement, then (``throughput``) the
    sustained-throughput trials (TCP ones paired with raw trials)."""
    ep = Endpoint(cluster="bench", pc=2, secret=SECRET)
    want = {"output": "out", "input": "in", "shape": SIZES[size], "dtype": "uint8"}
    if via == "unix":
        link = await ep.connect_unix(child.address, **want)
    else:
        host, port = child.address.rsplit(":", 1)
        link = await ep.connect_tcp(host, int(port), **want)
    pid = child.proc.pid
    res: dict[str, Any] = {"hop_latency_us": {}, "hop_latency_at_decode_us": {},
                           "mode": link.mode}
    for placement in PLACEMENTS:
        _place(pid, placement)
        lat = await _consume(link, "latency", lat_frames)
        res["hop_latency_us"][placement] = lat["hop_latency_us"]
        res["hop_latency_at_decode_us"][placement] = lat["hop_latency_at_decode_us"]
    if throughput:
        # Frames per throughput trial: about 0.3-1 s each at the expected rates.
        n = {("unix", False): 20000, ("unix", True): 10000,
             ("tcp", False): 6000, ("tcp", True): 1000}[via, size > 200_000]
        if args.quick:
            n //= 10
        if via == "unix":  # one host: the scheduler decides
            _place(pid, None)
            res.update(await _throughput(link, n, args.repeat))
        else:  # TCP stands for two hosts, pinned apart; also unpinned (see the docstring)
            for i, placement in enumerate(args.tcp_placement):
                pin = None if placement == "any" else placement
                _place(pid, pin)
                got = await _throughput(link, n, args.tcp_pairs, size=size, pin=pin)
                res.setdefault("tcp_placements", {})[placement] = got
                if i == 0:
                    res.update(got)  # the first placement is the headline figure
    _place(pid, None)
    link.send_control("bye")
    await asyncio.sleep(0.05)  # let "bye" leave before we hang up
    await ep.aclose()
    return res


def bench_channel(args: argparse.Namespace, tmp: str) -> dict[str, Any]:
    # Latency is measured in ``--lat-rounds`` rounds, each with a fresh producer process per
    # frame size, the sizes alternating in order: one producer process can be a few us
    # slower than another for its whole life (placement, memory), which a single process
    # per size turns into a false size dependence. Throughput runs in the last round.
    results: dict[str, Any] = {}
    rounds = max(1, args.lat_rounds)
    lat_frames = max(100, (500 if args.quick else 3000) // rounds)
    # One step per producer process, after it is done: never inside the timed hops.
    bar = Progress(len(args.via) * rounds * len(SIZES), "bench_transport channel",
                   unit="rounds")
    for via in args.via:
        per_round: dict[int, list[dict[str, Any]]] = {size: [] for size in SIZES}
        for r in range(rounds):
            for size in (list(SIZES) if r % 2 == 0 else list(reversed(SIZES))):
                child = _Child("channel", via, str(size), os.path.join(tmp, f"ch{size}.sock"),
                               str(args.buffers))
                try:
                    per_round[size].append(_run(_channel_round(
                        args, child, via, size, lat_frames, throughput=r == rounds - 1)))
                finally:
                    child.finish()
                bar.update(via=via, size=size)
        for size, rs in per_round.items():
            res = dict(rs[-1])
            for key in ("hop_latency_us", "hop_latency_at_decode_us"):
                res[key] = {
                    placement: {q: statistics.median(x[key][placement][q] for x in rs)
                                for q in rs[0][key][placement]}
                    | {"rounds_p50": [x[key][placement]["p50"] for x in rs]}
                    for placement in PLACEMENTS}
            results[f"{via}/{size}"] = res
    bar.close()
    return results


class _Sink(asyncio.BufferedProtocol):
    def __init__(self, total: int, done: asyncio.Future[float]) -> None:
        self.buf = memoryview(bytearray(1 << 20))
        self.left = total
        self.first = 0.0
        self.done = done

    def get_buffer(self, sizehint: int) -> memoryview:
        return self.buf

    def buffer_updated(self, nbytes: int) -> None:
        if not self.first:
            self.first = time.monotonic()
        self.left -= nbytes
        if self.left <= 0 and not self.done.done():
            self.done.set_result(time.monotonic() - self.first)


async def _raw_stream_trial(size: int, count: int, placement: str | None = None) -> float:
    """Frames/s of raw uvloop TCP streaming of ``count`` frames of ``size`` bytes from a
    child process into a BufferedProtocol (the baseline the channel is compared with), the
    two processes pinned as ``placement`` says (None: anywhere)."""
    child = _Child("stream", str(size), str(count), "-")
    try:
        _place(child.proc.pid, placement)
        loop = asyncio.get_running_loop()
        done: asyncio.Future[float] = loop.create_future()
        host, port = child.address.rsplit(":", 1)
        transport, _ = await loop.create_connection(lambda: _Sink(size * count, done),
                                                    host, int(port))
        elapsed = await done
        transport.close()
    finally:
        os.sched_setaffinity(0, set(_ALL_CPUS))  # the child is done with its pin
        child.finish()
    return count / elapsed


def bench_raw_tcp(args: argparse.Namespace, tmp: str) -> dict[str, Any]:
    results: dict[str, Any] = {}
    bar = Progress(len(SIZES) * args.repeat, "bench_transport raw_tcp", unit="trials")
    for size in SIZES:
        count = (300 if size > 200_000 else 1000) if args.quick else (
            3000 if size > 200_000 else 10000)
        rates = []
        for _ in range(args.repeat):
            rates.append(_run(_raw_stream_trial(size, count)))
            bar.update(size=size)  # between trials, outside the timed stream
        fps = statistics.median(rates)
        results[str(size)] = {"frames_per_s": fps, "MB_per_s": fps * size / 1e6,
                              "trials_frames_per_s": rates}
    bar.close()
    return results


SECTIONS: dict[str, Callable[[argparse.Namespace, str], dict[str, Any]]] = {
    "floor": bench_floor,
    "memcpy": bench_memcpy,
    "channel": bench_channel,
    "raw_tcp": bench_raw_tcp,
}


def verdicts(r: dict[str, Any]) -> dict[str, Any]:
    """The issue-3 targets as ratios of this run (None where a section was skipped)."""
    out: dict[str, Any] = {}
    ch, fl, raw = r.get("channel"), r.get("floor"), r.get("raw_tcp")
    if ch and not all(f"{via}/{size}" in ch for via in ("unix", "tcp") for size in SIZES):
        return out  # a partial run (--via): no verdicts
    small, big = "153600", "1228800"
    for placement in PLACEMENTS:
        if ch and fl:
            floor = fl["uds_pingpong_64B_one_way_us"][placement]["p50"]
            for size in (small, big):
                ratio = ch[f"unix/{size}"]["hop_latency_us"][placement]["p50"] / floor
                out[f"same_host_latency_{size}_vs_floor[{placement}]"] = {
                    "ratio": ratio, "target": "<= 5", "ok": ratio <= 5}
        if ch:
            lat = {size: ch[f"unix/{size}"]["hop_latency_us"][placement]["p50"]
                   for size in (small, big)}
            ratio = lat[big] / lat[small]
            out[f"same_host_latency_1.2MB_vs_150KB[{placement}]"] = {
                "ratio": ratio, "target": "<= 1.5", "ok": ratio <= 1.5}
    if ch:
        for size in (small, big):
            fps = ch[f"unix/{size}"]["frames_per_s"]
            out[f"same_host_fps_{size}"] = {"value": fps, "target": ">= 5000", "ok": fps >= 5000}
    if ch:
        for size in (small, big):
            ratio = ch[f"tcp/{size}"]["paired_ratio_vs_raw_tcp"]
            out[f"tcp_fps_{size}_vs_raw_paired"] = {"ratio": ratio, "target": ">= 0.7",
                                                    "ok": ratio >= 0.7}
            for placement, got in ch[f"tcp/{size}"].get("tcp_placements", {}).items():
                ratio = got["paired_ratio_vs_raw_tcp"]
                out[f"tcp_fps_{size}_vs_raw_paired[{placement}]"] = {
                    "ratio": ratio, "target": ">= 0.7", "ok": ratio >= 0.7}
    if ch and raw:
        for size in (small, big):
            tcp = ch[f"tcp/{size}"]
            tcp = tcp.get("tcp_placements", {}).get("any", tcp)  # the raw section is unpinned
            ratio = tcp["frames_per_s"] / raw[size]["frames_per_s"]
            out[f"tcp_fps_{size}_vs_raw_section"] = {"ratio": ratio, "target": ">= 0.7",
                                                     "ok": ratio >= 0.7}
    return out


def print_table(r: dict[str, Any]) -> None:
    m = r["machine"]
    print(f"{m['cpus']} CPUs, {m['loop']}, buffers={r['buffers']}; load average before "
          f"{m['loadavg_before'][0]:.1f}, after {m['loadavg_after'][0]:.1f} "
          "(a shared machine: figures are noisy)")
    if "floor" in r:
        for placement, f in r["floor"]["uds_pingpong_64B_one_way_us"].items():
            print(f"raw uvloop UDS ping-pong 64 B, one way [{placement}]: p50 {f['p50']:.1f} us"
                  f"  p99 {f['p99']:.1f} us")
    if "memcpy" in r:
        for size, v in r["memcpy"].items():
            print(f"memcpy {int(size):>9,} B: {v['p50_us']:.1f} us")
    if "channel" in r:
        heads = "".join(f"{'hop p50/p99 us [' + p + ']':>30}" for p in PLACEMENTS)
        print(f"{'channel':<14}{'mode':<6}{heads}{'frames/s':>10}{'MB/s':>8}{'lost':>6}")
        for key, v in r["channel"].items():
            cells = "".join(
                f"{'{:.1f} / {:.1f}'.format(v['hop_latency_us'][p]['p50'], v['hop_latency_us'][p]['p99']):>30}"
                for p in PLACEMENTS)
            print(f"{key:<14}{v['mode']:<6}{cells}{v['frames_per_s']:>10.0f}"
                  f"{v['MB_per_s']:>8.0f}{v['lost_or_out_of_order']:>6}")
    if "raw_tcp" in r:
        for size, v in r["raw_tcp"].items():
            print(f"raw uvloop TCP stream {int(size):>9,} B: {v['frames_per_s']:.0f} frames/s "
                  f"({v['MB_per_s']:.0f} MB/s)")
    for name, v in r.get("targets", {}).items():
        val = v.get("ratio", v.get("value"))
        print(f"target {name:<48} {val:>10.2f} {v['target']:<8} {'OK' if v['ok'] else 'MISS'}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--child":
        child_main(argv[1:])
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", default="runs/bench/transport.json", help="where to write results")
    ap.add_argument("--quick", action="store_true", help="fewer samples (smoke run)")
    ap.add_argument("--only", nargs="*", choices=sorted(SECTIONS), help="sections to run")
    ap.add_argument("--via", nargs="*", default=["unix", "tcp"], choices=["unix", "tcp"],
                    help="channel transports to measure")
    ap.add_argument("--buffers", type=int, default=BUFFERS,
                    help="send buffers of the benchmarked output (credits in flight)")
    ap.add_argument("--repeat", type=int, default=5,
                    help="throughput trials per case; the median is reported (noisy machine)")
    ap.add_argument("--lat-rounds", type=int, default=5,
                    help="hop latency: fresh producer processes per size, sizes alternating "
                         "(one process can run a few us slow for its whole life: 14 vs 20-28 us "
                         "seen at 150 KB); the median over rounds is reported")
    ap.add_argument("--tcp-placement", nargs="+", choices=[*PLACEMENTS, "any"], default=(
                        ["two_cpus", "any"] if "two_cpus" in PLACEMENTS else ["any"]),
                    help="TCP throughput trials, per placement: producer and consumer pinned "
                         "to different CPUs (two_cpus, standing for two machines: the "
                         "headline figure when first), or anywhere (any)")
    ap.add_argument("--tcp-pairs", type=int, default=9,
                    help="paired channel/raw TCP throughput trials per frame size; the "
                         "median ratio is reported")
    args = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="rpvb", dir="/tmp")
    results: dict[str, Any] = {
        "buffers": args.buffers, "tcp_placement": args.tcp_placement,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "loadavg_before": os.getloadavg(), "loop": "uvloop" if uvloop else "asyncio"}}
    try:
        for name in args.only or list(SECTIONS):
            results[name] = SECTIONS[name](args, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    results["machine"]["loadavg_after"] = os.getloadavg()
    results["targets"] = verdicts(results)
    print_table(results)
    save_json(args.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())

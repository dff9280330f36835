"""The node service in one event loop: start-up, FSS routing, refusal of bad peers, failures.

Clusters run at 30 fps for 45 frames (1.5 s) over real Unix sockets in a temporary
directory. No bound here depends on timing finer than "the run completes": the clusters run
under ``complete_queuing`` (:func:`_load`), so every frame must arrive however loaded the
machine is — under ``data_missing`` a machine that gives the suite a quarter of a core (seen
with two suites and a benchmark running on the 2 cores) drops frames, which would hide what
these tests check. Start-up loss still shows: a frame published before its consumer is
connected is gone in every mode.
"""

from __future__ import annotations

import asyncio
import os
import random
import shutil
import time
from pathlib import Path
from typing import Any

import pytest

from rpv_async import NodeFailed, wire
from rpv_async.config import Connection, loads_connection
from rpv_async.node import Node, TaskDef, invoke, resolve_task
from rpv_async.testing import run_cluster, short_tmpdir

DATA = Path(__file__).parent / "data" / "node"


def _load(name: str) -> Connection:
    """A data file under complete_queuing (see the module doc)."""
    text = (DATA / name).read_text()
    assert "error_mode" not in text
    return loads_connection(text.replace("frames: 45}", "frames: 45, error_mode: "
                                         "complete_queuing}"), file=str(DATA / name))


async def test_two_nodes_deliver_every_frame_from_frame_zero() -> None:
    conn = _load("two_node_small.yaml")
    results = await run_cluster(conn)
    post = results[2].summary["post"]
    # Start-up loses nothing: the epoch is broadcast only after every node is connected.
    assert post["frames"] == list(range(45))
    assert post["pattern_errors"] == 0
    assert results[1].summary["processed"] == 45
    assert results[0].summary["fss_ticks"] == 45 + 1  # frames + the sink's lag
    assert results[2].summary["lag"] == 1


async def test_fss_from_two_predecessors_is_acted_on_once() -> None:
    conn = _load("diamond.yaml")
    results = await run_cluster(conn)
    sink = results[4].summary
    assert sink["due"] == 45 and sink["processed"] == 45
    assert sink["fss_received"] == 45 + 2  # one per tick, not one per predecessor
    assert sink["post"]["pattern_errors"] == 0  # both gathered copies checked


async def _expect_closed(reader: asyncio.StreamReader) -> bool:
    try:
        async with asyncio.timeout(8):  # > the 5 s handshake timeout
            while await reader.read(4096):
                pass
    except TimeoutError:
        return False
    return True


async def _random_bytes(path: str) -> bool:
    reader, writer = await asyncio.open_unix_connection(path)
    writer.write(random.Random(7).randbytes(512))
    closed = await _expect_closed(reader)
    writer.close()
    return closed


async def _hello(path: str, *, cluster: str, secret: bytes) -> bool:
    """Open a control link claiming to be PC 2, proving ``secret``; True if refused."""
    reader, writer = await asyncio.open_unix_connection(path)
    nonce = wire.new_nonce()
    want = {"kind": "control"}
    writer.write(wire.encode_hello(cluster, 2, nonce, want))
    decoder = wire.Decoder()
    decoder.allowed = frozenset({wire.Kind.CHALLENGE, wire.Kind.WELCOME, wire.Kind.CONTROL})
    refused = True
    try:
        async with asyncio.timeout(8):
            while True:
                data = await reader.read(4096)
                if not data:
                    break
                for ev in decoder.feed(data):
                    if isinstance(ev, wire.Challenge):
                        mac = wire.client_mac(secret, cluster, 2, ev.pc, nonce, ev.nonce, want)
                        writer.write(wire.encode_proof(mac))
                    elif isinstance(ev, wire.Welcome):
                        refused = False
    except TimeoutError:
        refused = False
    writer.close()
    return refused


async def test_bad_peers_are_refused_while_real_peers_are_served() -> None:
    conn = _load("two_node_small.yaml")
    outcomes: dict[str, bool] = {}

    async def attack(nodes: dict[int, Node]) -> None:
        sync = nodes[0]
        while sync.last_fss < 5:  # the cluster is running
            await asyncio.sleep(0.01)
        assert sync.links.run_dir is not None
        path = os.path.join(sync.links.run_dir, "0.sock")
        outcomes["random bytes"] = await _random_bytes(path)
        outcomes["wrong secret"] = await _hello(path, cluster="small", secret=b"guess")
        outcomes["wrong cluster"] = await _hello(path, cluster="other",
                                                 secret=b"test-secret")
        outcomes["refused count"] = sync.links.refused_count >= 3

    results = await run_cluster(conn, on_nodes=attack)
    assert outcomes == {"random bytes": True, "wrong secret": True, "wrong cluster": True,
                        "refused count": True}
    # The real peers were served throughout: every frame arrived intact.
    post = results[2].summary["post"]
    assert post["frames"] == list(range(45)) and post["pattern_errors"] == 0


def _boom(inputs: Any, outputs: Any, async_inputs: Any, state: Any) -> None:
    if inputs.frame == 5:
        raise ValueError("boom")


@pytest.mark.parametrize("pc,keyword,inline", [(2, "rpv.sink", False), (2, "rpv.sink", True),
                                               (1, "rpv.source", True)])
async def test_a_task_error_fails_every_node_with_that_nodes_reason(pc: int, keyword: str,
                                                                    inline: bool) -> None:
    # In the worker thread, inline in the DPM task (the sink), and inline in the FSS
    # callback itself (a source), where the link would only log an exception: each must
    # fail every node with the failing node's reason.
    conn = _load("two_node_small.yaml")
    with pytest.raises(BaseExceptionGroup) as info:
        await run_cluster(conn, tasks={pc: TaskDef(keyword, _boom, inline=inline)},
                          timeout=20)
    failures = [e for e in info.value.exceptions if isinstance(e, NodeFailed)]
    assert len(failures) == 3
    for exc in failures:
        assert f"node {pc} user frame 5: ValueError: boom" in exc.reason, exc.reason


def test_the_sync_node_task_is_registered() -> None:
    assert resolve_task("rpv.sync").user is None


async def test_invoke_runs_one_pc_beside_the_others() -> None:
    # The paper's RPV_Invoke: PC 2 runs our own pre/user/post through invoke() (blocking, its
    # own event loop, in a thread); PCs 0 and 1 run in this loop.
    conn = _load("two_node_small.yaml")
    seen: list[int] = []

    def pre(args: dict[str, Any]) -> dict[str, Any]:
        return {"scale": args["scale"]}

    def user(inputs: Any, outputs: Any, async_inputs: Any, state: dict[str, Any]) -> None:
        assert not inputs["in"].flags.writeable  # inputs are read-only views
        seen.append(inputs.frame * state["scale"])

    def post(state: dict[str, Any]) -> dict[str, Any]:
        return {"count": len(seen)}

    run_dir = short_tmpdir()
    try:
        invoked = asyncio.create_task(asyncio.to_thread(
            invoke, conn, "complete_queuing", None, pre, user, post, {"scale": 2}, pc=2,
            secret=b"test-secret", run_dir=run_dir))
        results = await run_cluster(conn, pcs=[0, 1], run_dir=run_dir)
        result = await invoked
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)
    assert result.ok and result.summary["post"] == {"count": 45}
    assert seen == [2 * f for f in range(45)]
    assert results[1].summary["processed"] == 45


async def test_due_frames_follow_round_robin_residues() -> None:
    # produces() caches each node's (modulus, residue) rules: it must agree with the plan's
    # edges for every node — the workers get alternate frames, the merging sink all of them.
    conn = loads_connection((DATA / "temporal.yaml").read_text(), file=str(DATA / "temporal.yaml"))
    node = Node(conn, 4, secret=b"s", run_dir=None)
    try:
        for pc in conn.nodes:
            for f in range(12):
                by_input: dict[str, bool] = {}
                for e in node.plan.edges_into(pc, is_async=False):
                    gets = e.modulus <= 1 or e.residue is None or f % e.modulus == e.residue
                    by_input[e.input] = by_input.get(e.input, False) or gets
                assert node.due.produces(pc, f) == all(by_input.values()), (pc, f)
        # Frame t goes to worker 2 + (t mod 2) (temporal.yaml): exactly alternate frames.
        assert [f for f in range(6) if node.due.produces(2, f)] == [0, 2, 4]
        assert [f for f in range(6) if node.due.produces(3, f)] == [1, 3, 5]
        assert all(node.due.produces(4, f) for f in range(6))
        assert node.judge.due_frames == 40
    finally:
        node.executor.shutdown()


async def test_progress_snapshots_wait_for_the_middle_of_a_frame_period() -> None:
    conn = _load("two_node_small.yaml")  # 30 fps
    node = Node(conn, 1, secret=b"s", run_dir=None)
    try:
        assert node.report.quiet_delay() == 0.0  # no FSS yet: report at once
        period = node.period
        for since in (0.0, 0.004, 0.2 * period, 0.49 * period, 0.6 * period, 0.99 * period):
            node.fsm.last_fss = 7
            node.fsm.last_fss_at = time.monotonic() - since
            delay = node.report.quiet_delay()
            # Lands at the middle of this period or the next: 0.5 period (+k periods) after
            # the FSS, within 2 ms for the time this code itself takes on a loaded machine.
            offset = (since + delay) % period
            assert abs(offset - 0.5 * period) < 0.002, (since, delay)
            assert 0.0 < delay <= period
    finally:
        node.executor.shutdown()


async def test_without_a_run_directory_the_plan_sends_every_link_over_tcp() -> None:
    # The plan decides the transport; a node without a run directory has no Unix sockets,
    # so its plan says TCP for every link and the node carries that out (copying links).
    import socket

    with socket.socket() as probe:  # three free-looking ports in a row, from a free one
        probe.bind(("127.0.0.1", 0))
        base = probe.getsockname()[1]
    base = base if base + 3 < 65536 else 40000
    conn = loads_connection(f"""\
cluster: {{name: tcp_only, frame_rate: 60, sync: 0, frames: 12, base_port: {base}}}
nodes:
  0: {{keyword: rpv.sync}}
  1: {{keyword: rpv.source, outputs: {{out: {{shape: [64], dtype: uint8}}}}}}
  2: {{keyword: rpv.sink, inputs: {{in: {{from: 1.out}}}}}}
""")
    nodes = [Node(conn, pc, secret=b"s", run_dir=None) for pc in sorted(conn.nodes)]
    assert {n.plan.transport(a, b) for n in nodes for a in range(3) for b in range(3)} == {"tcp"}
    results = await asyncio.wait_for(asyncio.gather(*(n.run() for n in nodes)), 60)
    sink = results[2].summary
    assert sink["processed"] == 12 and sink["post"]["pattern_errors"] == 0
    assert sink["links"]["inputs"]["1.out->in"]["mode"] == "copy"  # payload over TCP


def test_rpv_node_reads_its_runtime_options_once_from_its_command_line() -> None:
    from rpv_async.cli.node import _parser, runtime_options
    from rpv_async.node import RuntimeOptions

    plain = runtime_options(_parser().parse_args(["--pc", "1", "f.yaml"]), {})
    assert plain == RuntimeOptions()
    given = runtime_options(_parser().parse_args(
        ["--pc", "1", "f.yaml", "--restart-lost", "--realtime", "--profile-dir", "/p"]),
        {"RPV_PROFILE_DIR": "/env"})
    assert given == RuntimeOptions(restart_lost=True, realtime=True, profile_dir="/p")
    from_env = runtime_options(_parser().parse_args(["--pc", "1", "f.yaml"]),
                               {"RPV_PROFILE_DIR": "/env"})
    assert from_env.profile_dir == "/env"  # the documented default of --profile-dir
    assert given.summary() == {"restart_lost": True, "realtime": True, "profile_dir": "/p"}


def test_a_node_reports_its_statistics_before_it_runs() -> None:
    # statistics(): the summary's counters plus the FSS queue depth, on a node built but not
    # run (nothing due yet, nothing queued, nothing dropped).
    conn = _load("two_node_small.yaml")
    node = Node(conn, 2, secret=b"s", run_dir=None)
    try:
        stats = node.statistics()
        assert stats["fss_queue"] == 0
        assert {k: v for k, v in stats.items() if k != "fss_queue"} == node.summary()
        assert stats["processed"] == 0 and stats["dropped"] == {}
    finally:
        node.executor.shutdown()

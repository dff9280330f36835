"""Surviving a lost optional node (issue 10, graceful degradation), keyword resolution of
``pkg.name`` tasks, and ``post()`` results in the launcher's summary.

The cluster runs use ``data/loss/gather4.yaml``: a sync PC, two optional sources and a sink
gathering both with ``min_sources: 1`` (150 frames, 5 s at 30 fps). One source is SIGKILLed
once the sink has processed 40 frames.
"""

from __future__ import annotations

import asyncio
import os
import signal
import sys
from pathlib import Path

import pytest

from rpv_async.config import load_connection
from rpv_async.launcher import NodeProcess, simulate
from rpv_async.launcher._sim import post_line
from rpv_async.node._task import resolve_task

DATA = Path(__file__).parent / "data" / "loss"
FRAMES = 150
KILL_AFTER = 40  # sink frames processed before the kill


def _private_copy(tmp_path: Path, **replace: str) -> Path:
    """The gather file under a unique path (the run's sockets and processes are ours)."""
    text = (DATA / "gather4.yaml").read_text()
    for old, new in replace.items():
        text = text.replace(old, new)
    path = tmp_path / "gather4.yaml"
    path.write_text(text)
    return path


async def _kill_pc2(procs: dict[int, NodeProcess]) -> None:
    while procs[3].status.get("processed", 0) < KILL_AFTER:
        await asyncio.sleep(0.05)
    assert procs[2].proc is not None
    os.kill(procs[2].proc.pid, signal.SIGKILL)


# -- keyword resolution -----------------------------------------------------------------
def test_a_dotted_keyword_imports_its_package_nodes_module(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    monkeypatch.syspath_prepend(str(DATA))
    monkeypatch.delitem(sys.modules, "losspkg", raising=False)
    monkeypatch.delitem(sys.modules, "losspkg.nodes", raising=False)
    found = resolve_task("losspkg.echo")
    assert found.keyword == "losspkg.echo" and found.doc.startswith("test task")
    with pytest.raises(LookupError) as err:
        resolve_task("losspkg.nope")
    assert "'losspkg.nope'" in str(err.value) and "imported losspkg.nodes" in str(err.value)
    with pytest.raises(LookupError, match="no module nosuchpkg.nodes or nosuchpkg.tasks"):
        resolve_task("nosuchpkg.thing")


def test_post_line_puts_run_folder_first_and_summarises_lists() -> None:
    line = post_line({"frames": [1, 2, 3], "received": 3, "run_folder": "runs/x",
                      "latency_ms": {"p50": 1.0}})
    assert line == "run_folder=runs/x frames=<3 items> latency_ms=<1 items> received=3"
    assert len(post_line({"k": "x" * 1000})) == 300


# -- a lost camera ------------------------------------------------------------------------
@pytest.mark.timeout(40)
async def test_a_killed_optional_source_leaves_the_sink_running_on_the_other(
        tmp_path: Path) -> None:
    file = _private_copy(tmp_path)
    conn = load_connection(file)
    with open(os.devnull, "w") as devnull:
        result = await simulate(conn, str(file), live=False, out=devnull,
                                on_started=_kill_pc2, timeout=30)
    s = result.summary()
    assert result.ok and s["failed"] is None and s["lost"] == [2]
    assert s["nodes"]["2"]["exit_code"] == -signal.SIGKILL and s["nodes"]["2"]["lost"]
    assert s["nodes"]["2"]["losses"] == ["killed by signal SIGKILL"]
    # The surviving source and the sink ran to the end.
    # (Bounds allow a few frames dropped for lateness: the 2-core host is shared.)
    assert s["nodes"]["1"]["due"] == FRAMES and s["nodes"]["1"]["exit_code"] == 0
    assert s["nodes"]["1"]["processed"] >= FRAMES - 10
    sink = s["nodes"]["3"]
    assert sink["exit_code"] == 0 and sink["due"] == FRAMES
    remaining = FRAMES - KILL_AFTER
    # Issue 10's target is >= 95 % of the remaining frames (measured 100 % on an idle
    # host); 90 % here leaves room for load from elsewhere.
    assert sink["processed"] >= KILL_AFTER + 0.9 * remaining, sink
    assert sink["post"]["pattern_errors"] == 0 and sink["post"]["last"] == FRAMES - 1
    loss = sink["peer_loss"]
    assert [lp["pc"] for lp in loss["lost"]] == [2] and loss["lost"][0]["back_from"] is None
    since = loss["lost"][0]["since"]
    assert KILL_AFTER - 5 <= since <= KILL_AFTER + 15  # noticed within half a second
    # The frames the sink ran from ``since`` (the first frame that may lack 2.out) lacked
    # it, except at most 2 that PC 2 had delivered before it died and the sink had not
    # judged yet (its lag); before ``since``, at most 2 lacked it: in flight when it died,
    # and at most 5 because they reached the sink late (a loaded host; the same allowance
    # as 1.out below). Frames the sink dropped for lateness never ran: not counted.
    ran_after = sum(f >= since for f in sink["post"]["frames"])
    missing_2 = loss["missing_by_source"]["2.out"]
    assert ran_after - 2 <= missing_2 <= ran_after + 2 + 5, (ran_after, loss)
    missing_1 = loss["missing_by_source"].get("1.out", 0)
    assert missing_1 <= 5, loss  # (late on a loaded host)
    # degraded = the frames run with some source missing: those lacking 2.out or 1.out.
    assert max(missing_2, missing_1) <= loss["degraded"] <= missing_2 + missing_1, loss
    assert abs(loss["frames_without"]["2"] - (FRAMES - since)) <= 2, loss
    assert not os.path.exists(result.run_dir)
    # (The suite's autouse fixture checks for child processes and /dev/shm/rpv* segments.)


@pytest.mark.timeout(40)
async def test_a_restarted_source_rejoins_and_the_sink_takes_both_again(tmp_path: Path
                                                                       ) -> None:
    n = 180  # 6 s: room for a restart that is slow on a loaded host
    file = _private_copy(tmp_path)
    conn = load_connection(file, frames=n)
    with open(os.devnull, "w") as devnull:
        result = await simulate(conn, str(file), frames=n, live=False, out=devnull,
                                on_started=_kill_pc2, timeout=35, restart_lost=True,
                                restart_nice=0)  # (rpv-sim's +10 only slows the test)
    s = result.summary()
    assert result.ok and s["lost"] == [2]
    # --restart-lost reached every node as a runtime option (once an environment variable).
    assert s["nodes"]["3"]["options"]["restart_lost"] is True
    node2 = s["nodes"]["2"]
    assert node2["restarts"] == 1 and not node2["lost"] and node2["exit_code"] == 0
    loss = s["nodes"]["3"]["peer_loss"]
    (lp,) = loss["lost"]
    since, back = lp["since"], lp["back_from"]
    # Back before the end (a fresh Python process, its links, the epoch: 0.6-2 s measured).
    assert back is not None and since < back < n - 15, lp
    # The restarted node was due exactly the frames from its join frame on; a fresh process
    # may drop a few of its first ones (cold worker, page faults on a loaded 2-core host).
    assert node2["due"] == n - back, (node2, lp)
    assert node2["processed"] >= 0.8 * node2["due"], (node2, lp)
    # The sink: every frame processed; only the frames of the gap lacked 2.out.
    sink = s["nodes"]["3"]
    # (A loaded host may make a frame late: a few drops or late 1.out frames are allowed.)
    assert sink["due"] == n and sink["processed"] >= n - 15, sink
    assert sink["post"]["pattern_errors"] == 0
    assert back - since - 10 <= loss["missing_by_source"]["2.out"] <= back - since + 2, loss
    assert loss["missing_by_source"].get("1.out", 0) <= 5, loss


@pytest.mark.timeout(40)
async def test_losing_every_source_below_min_sources_fails_the_run_promptly(
        tmp_path: Path) -> None:
    # The sink needs min_sources 1 of sources 1 and 2 (also its FSS forwarders). With both
    # gone the run can produce nothing more: it must fail at once, naming both losses,
    # instead of passing as "ok, degraded" (issue 14) or hanging without an FSS.
    file = _private_copy(tmp_path)
    conn = load_connection(file)

    async def kill_both(procs: dict[int, NodeProcess]) -> None:
        await _kill_pc2(procs)
        assert procs[1].proc is not None
        os.kill(procs[1].proc.pid, signal.SIGKILL)

    with open(os.devnull, "w") as devnull:
        result = await simulate(conn, str(file), live=False, out=devnull,
                                on_started=kill_both, timeout=30)
    s = result.summary()
    assert not result.ok and result.exit_code == 1 and s["lost"] == [1, 2]
    assert s["failed"]["pc"] == 3
    assert s["failed"]["reason"] == ("0 of 2 sources alive, min_sources 1 (PC 3); "
                                     "PC 1: killed by signal SIGKILL; "
                                     "PC 2: killed by signal SIGKILL")
    # Ended within a few seconds of the loss (GRACE_S + KILL_S at most), not at the
    # 30 s timeout and not after the full 5 s of frames plus a stall.
    assert result.wall_s < 20


@pytest.mark.timeout(40)
async def test_an_optional_node_whose_task_fails_is_lost_not_fatal(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # PC 2 runs losspkg.flaky (found through losspkg.nodes: the keyword rule of
    # resolve_task, in a real node process), whose user() raises at frame 60.
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(DATA), *filter(None, [os.environ.get("PYTHONPATH")])]))
    file = _private_copy(tmp_path, **{
        "  2:\n    keyword: rpv.source": "  2:\n    keyword: losspkg.flaky\n"
                                          "    args: {fail_at: 60}"})
    conn = load_connection(file)
    assert conn.node(2).keyword == "losspkg.flaky"
    with open(os.devnull, "w") as devnull:
        result = await simulate(conn, str(file), live=False, out=devnull, timeout=30)
    s = result.summary()
    assert result.ok and s["lost"] == [2]
    assert s["nodes"]["2"]["exit_code"] == 1
    assert "flaky camera gave up at frame 60" in s["nodes"]["2"]["losses"][0]
    sink = s["nodes"]["3"]
    assert sink["processed"] >= 0.9 * FRAMES and sink["post"]["pattern_errors"] == 0
    (lp,) = sink["peer_loss"]["lost"]
    assert 58 <= lp["since"] <= 75, lp


# -- too few cameras left, and who is blamed ------------------------------------------------
def _losspkg_path(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(DATA), *filter(None, [os.environ.get("PYTHONPATH")])]))


@pytest.mark.timeout(40)
async def test_fewer_live_sources_than_min_sources_fails_the_run_with_each_error(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Both optional sources fail in pre (restart: true must not retry a set-up error), the
    # sink needs min_sources 1: the run must fail, not pass as "ok, degraded".
    _losspkg_path(monkeypatch)
    broken = "keyword: losspkg.broken\n    restart: true"
    file = _private_copy(tmp_path, **{"keyword: rpv.source": broken})
    conn = load_connection(file)
    with open(os.devnull, "w") as devnull:
        result = await simulate(conn, str(file), live=False, out=devnull, timeout=30)
    s = result.summary()
    assert not result.ok and result.exit_code == 1
    assert s["failed"]["pc"] == 3, s["failed"]
    reason = s["failed"]["reason"]
    assert "0 of 2 sources alive, min_sources 1" in reason
    for pc in (1, 2):  # each camera's own error
        assert f"PC {pc}: node {pc} pre: OSError: camera of PC {pc} cannot be opened" in reason
        assert s["nodes"][str(pc)]["restarts"] == 0


@pytest.mark.timeout(40)
async def test_a_pre_error_on_the_sink_is_blamed_on_the_sink_not_the_sync_pc(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _losspkg_path(monkeypatch)
    file = _private_copy(tmp_path, **{"keyword: rpv.sink": "keyword: losspkg.broken"})
    conn = load_connection(file)
    with open(os.devnull, "w") as devnull:
        result = await simulate(conn, str(file), live=False, out=devnull, timeout=30)
    assert not result.ok and result.failed_pc == 3
    # The sink's own error, word for word, even when its sources' loss (they lose their
    # consumer) broke its min_sources first: the consumer's own failure is the cause
    # (rpv_async.launcher._sim; it came out as "0 of 2 sources alive, ...; link 1->3 lost"
    # in 2 of 10 loaded runs before).
    assert (result.reason or "").startswith("node 3 pre: OSError: camera of PC 3 cannot be opened")

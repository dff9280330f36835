"""A cluster across two Linux network namespaces over TCP: two "PCs" joined by a veth pair.

PCs 0 (sync) and 1 (source) run in namespace A (10.213.0.1), PC 2 (sink) in namespace B
(10.213.0.2); the addresses exist only inside the namespaces. The 1 → 2 frames and the
control links to the sync PC cross the veth, so this exercises exactly what a two-machine
cluster does (host-based transport choice, TCP listen/connect on a real interface, the
handshake) without a second machine. Skipped cleanly where namespaces cannot be made (not
root, no ``ip``, a container without CAP_SYS_ADMIN); the namespaces are always deleted.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from rpv_async.config import build_plan, load_connection

FRAMES = 60
FRAME_BYTES = 120 * 160 * 2
ADDR_A, ADDR_B = "10.213.0.1", "10.213.0.2"


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)


@pytest.fixture
def namespaces() -> Iterator[tuple[str, str]]:
    if shutil.which("ip") is None or os.geteuid() != 0:
        pytest.skip("needs root and iproute2 to make network namespaces")
    tag = f"rpv{os.getpid() % 100000}"
    a, b = f"{tag}a", f"{tag}b"
    made: list[str] = []
    try:
        for ns in (a, b):
            if _ip("netns", "add", ns).returncode != 0:
                pytest.skip(f"cannot create network namespace {ns}")
            made.append(ns)
        steps = [
            ("link", "add", f"{tag}va", "type", "veth", "peer", "name", f"{tag}vb"),
            ("link", "set", f"{tag}va", "netns", a), ("link", "set", f"{tag}vb", "netns", b),
            ("-n", a, "addr", "add", f"{ADDR_A}/24", "dev", f"{tag}va"),
            ("-n", b, "addr", "add", f"{ADDR_B}/24", "dev", f"{tag}vb"),
            ("-n", a, "link", "set", f"{tag}va", "up"), ("-n", b, "link", "set", f"{tag}vb", "up"),
            ("-n", a, "link", "set", "lo", "up"), ("-n", b, "link", "set", "lo", "up"),
        ]
        for step in steps:
            done = _ip(*step)
            if done.returncode != 0:
                pytest.skip(f"cannot set up the veth pair: ip {' '.join(step)}: {done.stderr}")
        yield a, b
    finally:
        # Deleting a namespace deletes the veth end inside it, and with it the pair.
        for ns in made:
            _ip("netns", "del", ns)
        _ip("link", "del", f"{tag}va")  # only if it never moved into a namespace


def _rx_bytes(ns: str, dev: str) -> int:
    out = _ip("-n", ns, "-j", "-s", "link", "show", dev)
    return int(json.loads(out.stdout)[0]["stats64"]["rx"]["bytes"])


@pytest.mark.slow
@pytest.mark.timeout(60)
def test_two_pcs_in_two_namespaces_over_tcp(namespaces: tuple[str, str]) -> None:
    a, b = namespaces
    run_dir = tempfile.mkdtemp(prefix="rpv-", dir="/tmp")
    try:
        conf = Path(run_dir) / "netns.yaml"
        # Fixed ports are safe: nothing else listens inside these fresh namespaces.
        conf.write_text(f"""\
cluster: {{name: netns, frame_rate: 30, sync: 0, frames: {FRAMES}, base_port: 47100,
           error_mode: complete_queuing}}
nodes:
  0: {{keyword: rpv.sync, host: {ADDR_A}}}
  1:
    keyword: rpv.source
    host: {ADDR_A}
    outputs: {{out: {{shape: [120, 160, 2], dtype: uint8}}}}
  2:
    keyword: rpv.sink
    host: {ADDR_B}
    inputs: {{in: {{from: 1.out}}}}
""")
        plan = build_plan(load_connection(conf))
        assert [e.transport for e in plan.edges_into(2)] == ["tcp"]
        env = {**os.environ, "RPV_SECRET": "netns-test-secret", "RPV_RUN_DIR": run_dir}
        procs = {pc: subprocess.Popen(
            ["ip", "netns", "exec", ns, sys.executable, "-m", "rpv_async.cli.node", "--pc",
             str(pc), str(conf), "--status"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, env=env) for pc, ns in ((0, a), (1, a), (2, b))}
        outs: dict[int, tuple[str, str]] = {}
        try:
            for pc, proc in procs.items():
                outs[pc] = proc.communicate(timeout=40)
        finally:
            for proc in procs.values():
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
        for pc, proc in procs.items():
            assert proc.returncode == 0, (pc, outs[pc][1][-2000:])
        result = next(json.loads(line.split(" ", 1)[1])
                      for line in outs[2][0].splitlines() if line.startswith("RPV-RESULT"))
        post = result["summary"]["post"]
        assert post["frames"] == list(range(FRAMES)) and post["pattern_errors"] == 0
        # The frames really crossed the veth into namespace B (not a local shortcut).
        assert _rx_bytes(b, f"{a[:-1]}vb") >= FRAMES * FRAME_BYTES
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)

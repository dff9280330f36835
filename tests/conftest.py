"""Suite-wide guards: no test may leave child processes or shared-memory segments behind."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

_SHM = Path("/dev/shm")


def _our_segments() -> set[str]:
    # Every segment this project creates is named rpv-* (see rpv_async.channel).
    if not _SHM.is_dir():
        return set()
    return {p.name for p in _SHM.iterdir() if p.name.startswith("rpv")}


def _children() -> set[int]:
    me = os.getpid()
    kids: set[int] = set()
    try:
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            # Field 4 (after the parenthesised command) is the parent PID.
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[1]) == me and fields[0] != "Z":
                kids.add(int(entry.name))
    except OSError:
        pass
    return kids


@pytest.fixture(autouse=True)
def _no_leaks() -> Iterator[None]:
    before_shm = _our_segments()
    before_kids = _children()
    yield
    leaked_shm = _our_segments() - before_shm
    leaked_kids = _children() - before_kids
    assert not leaked_shm, f"test left shared-memory segments behind: {sorted(leaked_shm)}"
    assert not leaked_kids, f"test left child processes behind: {sorted(leaked_kids)}"

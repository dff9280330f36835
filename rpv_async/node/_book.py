"""The DRM's filing of received frames, and which frames a node is due: plain data, no I/O.

:class:`DueFrames` answers "is node ``pc`` due frame ``f``?" from the plan (a round-robin
worker of temporal parallelism is due every k-th frame, its merger all of them).
:class:`FrameBook` files received frames by input and frame number, records the frames an
upstream node said it will never send (``skip``, a lost or stalled peer), and answers the
data-transfer sync check. The frame policy (:mod:`rpv_async.node._policy`) reads both; the
driver (:mod:`rpv_async.node._dpm`) files frames and prunes them. Nothing here touches a
socket or a clock: releasing a frame calls the credit callback it was filed with.
"""

from __future__ import annotations

from typing import Any, Protocol

from numpy.typing import NDArray

from rpv_async import wire
from rpv_async.channel import FrameMeta
from rpv_async.config import NodeSpec, OutputRef, Plan
from rpv_async.node._task import FrameWindow, Inputs

__all__ = ["DueFrames", "FrameBook", "Filed"]


class Filed(Protocol):
    """A complete frame as the book files it (the DRM's received frame is one): its
    metadata, read-only array, the producer output it came from, when it became readable
    (``time.monotonic()`` s), and ``release()``, which returns its credit."""

    @property
    def meta(self) -> FrameMeta: ...
    @property
    def array(self) -> NDArray[Any]: ...
    @property
    def source(self) -> OutputRef: ...
    @property
    def arrival(self) -> float: ...
    def release(self) -> None: ...

# Per sync input of a node, its edges' (modulus, residue): the frame filter of each edge.
_Rules = tuple[tuple[tuple[int, int | None], ...], ...]


class DueFrames:
    """Which frames each node of the plan is due (judged from its edges' residues).

    ``join_frame``: this node's first due frame (later for a restarted node that rejoins);
    ``frames``: the run's frame count (0: until stopped); ``idle``: a pure sync PC, which
    emits the FSS and is due no frame.
    """

    def __init__(self, plan: Plan, pc: int, *, frames: int, idle: bool) -> None:
        self.plan = plan
        self.pc = pc
        self.frames = frames
        self.idle = idle
        self.join_frame = 0
        self._rules: dict[int, _Rules] = {}

    def is_due(self, frame: int) -> bool:
        """Whether this node processes ``frame``: every sync input has a source that sends
        it (a round-robin worker gets every k-th frame; its merger gets them all)."""
        if frame < self.join_frame or (self.frames and frame >= self.frames):
            return False
        if self.idle:
            return False
        return self.produces(self.pc, frame)

    def produces(self, pc: int, frame: int) -> bool:
        """Whether node ``pc`` is due ``frame`` (so, as a producer, will ever send it)."""
        rules = self._rules.get(pc)
        if rules is None:
            rules = self._rules[pc] = self._residue_rules(pc)
        # Every input needs one edge that carries the frame (an empty input list: due).
        return all(any(m <= 1 or r is None or frame % m == r for m, r in edges)
                   for edges in rules)

    def _residue_rules(self, pc: int) -> _Rules:
        """The plan is fixed for the node's life and ``produces`` runs several times per
        frame, so each node's edges are walked once."""
        by_input: dict[str, list[tuple[int, int | None]]] = {}
        for edge in self.plan.edges_into(pc, is_async=False):
            by_input.setdefault(edge.input, []).append((edge.modulus, edge.residue))
        return tuple(tuple(v) for v in by_input.values())

    def count(self) -> int:
        """How many frames this node is due in the whole run (0: until stopped)."""
        if self.idle or not self.frames:
            return 0
        return sum(1 for f in range(self.frames) if self.is_due(f))


class FrameBook:
    """Received frames by input and frame number, and the frames upstream skipped."""

    def __init__(self, spec: NodeSpec, due: DueFrames) -> None:
        self.spec = spec
        self.due = due
        self.sources = {name: ispec.sources for name, ispec in spec.inputs.items()}
        self.min_sources = spec.min_sources
        # input name -> frame number -> received frames (one per source)
        self.store: dict[str, dict[int, list[Filed]]] = {n: {} for n in spec.inputs}
        # input name -> frame number -> why upstream will never send it
        self.skipped: dict[str, dict[int, str]] = {n: {} for n in spec.inputs}

    def file(self, input_name: str, frame: Filed) -> None:
        self.store[input_name].setdefault(frame.meta.frame, []).append(frame)

    def skip(self, input_name: str, frame: int, reason: str) -> None:
        self.skipped[input_name][frame] = reason

    def release_below(self, input_name: str, frame: int, in_use: dict[int, Filed],
                      deferred: dict[int, Filed]) -> None:
        """Release every stored frame of ``input_name`` older than ``frame``; frames a
        running ``user`` call still reads (``in_use``) move to ``deferred`` instead."""
        frames = self.store[input_name]
        for f in [f for f in frames if f < frame]:
            for rf in frames.pop(f):
                if id(rf) in in_use:
                    deferred[id(rf)] = rf
                else:
                    rf.release()
        skipped = self.skipped[input_name]
        for f in [f for f in skipped if f < frame]:
            del skipped[f]

    # -- the data-transfer sync check -----------------------------------------------------
    def transfer_check(self, f: int, *, minimum: bool) -> tuple[str, dict[str, float]]:
        """``("ok" | "missing" | "upstream", arrivals)`` for frame ``f`` on every input:
        ``missing`` while a due part may still come, ``upstream`` when one never will.
        ``minimum``: a gathering input with ``min_sources`` is complete with that many."""
        arrivals: dict[str, float] = {}
        status = "ok"
        produces = self.due.produces
        for name, sources in self.sources.items():
            have = self.store[name].get(f, [])
            got = {rf.source for rf in have}
            if have:
                arrivals[name] = max(rf.arrival for rf in have)
            expected = [s for s in sources if produces(s.pc, f)]
            missing = [s for s in expected if s not in got]
            if not missing:
                continue
            need = len(expected)
            if minimum and self.min_sources is not None:
                need = min(need, self.min_sources)
            if len(got) >= need:
                continue
            if f not in self.skipped[name]:
                status = "missing"  # outranks "upstream": the frame may still come
            elif status == "ok":
                status = "upstream"
        return status, arrivals

    # -- what user reads ------------------------------------------------------------------
    def held_by(self, f: int, windows: dict[str, int]) -> list[Filed]:
        """The stored frames a ``user`` call of frame ``f`` reads (its input windows)."""
        store = self.store
        return [rf for name, k in windows.items()
                for n in range(f - k + 1, f + 1) for rf in store[name].get(n, [])]

    def inputs(self, f: int) -> tuple[Inputs, float, list[tuple[int, float]], int]:
        """Inputs of frame f, its capture time, the hops so far and the INCOMPLETE flag."""
        arrays: dict[str, Any] = {}
        metas: dict[str, Any] = {}
        missing: dict[str, tuple[str, ...]] = {}
        produces = self.due.produces
        for name, ispec in self.spec.inputs.items():
            frames = self.store[name]

            def pick(n: int, sources: tuple[Any, ...] = ispec.sources,
                     frames: dict[int, list[Filed]] = frames) -> Any:
                by_src = {rf.source: rf for rf in frames.get(n, [])}
                if len(sources) == 1:
                    rf = by_src.get(sources[0])
                    return None if rf is None else rf.array
                present = [by_src[s].array if s in by_src else None for s in sources]
                # Round-robin merge (temporal parallelism): exactly one source has the frame.
                if sum(a is not None for a in present) == 1 and not all(
                        produces(s.pc, n) for s in sources):
                    return next(a for a in present if a is not None)
                return tuple(present)

            if ispec.frames == 1:
                arrays[name] = pick(f)
            else:
                numbers = [n for n in range(f, f - ispec.frames, -1) if n in frames]
                arrays[name] = FrameWindow([pick(n) for n in numbers], numbers)
            due = frames.get(f, [])
            got = {rf.source for rf in due}
            absent = tuple(str(s) for s in ispec.sources
                           if s not in got and produces(s.pc, f))
            if absent:
                missing[name] = absent
            if due:
                metas[name] = due[0].meta
        capture, hops, flags = self.origin(f)
        return Inputs(f, arrays, metas, bool(flags), missing), capture, hops, flags

    def origin(self, f: int) -> tuple[float, list[tuple[int, float]], int]:
        """Frame f's earliest capture time (0.0: none), that frame's hops, INCOMPLETE flag."""
        capture = 0.0
        hops: list[tuple[int, float]] = []
        flags = 0
        for frames in self.store.values():
            due = frames.get(f)
            if not due:
                continue
            first = min(due, key=lambda rf: rf.meta.capture_ts)
            if not capture or first.meta.capture_ts < capture:
                capture = first.meta.capture_ts
                hops = list(first.meta.hops)
            for rf in due:
                flags |= rf.meta.flags & wire.FLAG_INCOMPLETE
        return capture, hops, flags

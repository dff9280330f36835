"""The task API (the paper's ``RPV_Invoke`` arguments) and the keyword registry.

A task is three functions (paper Fig. 5): ``pre(args) -> state`` once before the loop,
``user(inputs, outputs, async_inputs, state)`` once per frame signal, and ``post(state)``
once after the last frame. ``user`` is written like still-image code:

* ``inputs`` (:class:`Inputs`): mapping input name → read-only array of the due frame, already
  received and matched by frame number; with ``frames: k`` on the input, a
  :class:`FrameWindow` of the k most recent due frames (newest first) with their numbers.
* ``outputs`` (:class:`Outputs`): mapping output name → writable array that IS the send
  buffer; everything written is sent when ``user`` returns. ``outputs.send_async(name, v)``
  sends async data at any moment (never blocks); ``outputs.cancelled`` turns true when the
  node gave up on this frame (``incomplete_data`` deadline) — poll it to stop early.
* ``async_inputs`` (:class:`AsyncInputs`): mapping async input name → the latest
  :class:`AsyncValue` (``None`` before the first), or with ``num: k`` a tuple of the k latest.

Keywords: ``@task("my.keyword")`` registers a user function (with optional ``pre``/``post``);
a keyword of the form ``package.module:name`` is imported on demand; ``rpv.*`` keywords are
the built-in tasks of :mod:`rpv_async.tasks`, one layer up: they register through this
module when ``rpv_async`` is imported (its ``__init__`` imports them), so nothing here
imports that layer.

Arguments: a task may declare ``args_model``, a pydantic model of its ``args:`` block (extra
keys forbidden); :func:`check_args` validates a node's args against it when the node starts,
before ``pre``, so a misspelt or wrong argument is an error naming the PC and the key instead
of being ignored.
"""

from __future__ import annotations

import importlib
import importlib.util
import threading
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ValidationError

__all__ = [
    "AsyncInputs",
    "AsyncValue",
    "FrameWindow",
    "Inputs",
    "Outputs",
    "TaskDef",
    "check_args",
    "registered_tasks",
    "resolve_task",
    "task",
]

UserFunc = Callable[["Inputs", "Outputs", "AsyncInputs", Any], None]
PreFunc = Callable[[dict[str, Any]], Any]
PostFunc = Callable[[Any], "dict[str, Any] | None"]


@dataclass(frozen=True)
class TaskDef:
    """A registered task: the three functions of ``RPV_Invoke``.

    ``pre(args)`` gets the node's ``args`` from the connection file (plus ``"_pc"``,
    ``"_frames"``, ``"_frame_rate"`` and ``"_context"``, the node's
    :class:`~rpv_async.node.TaskContext`: :func:`~rpv_async.node.task_context` reads it)
    and returns the state passed to ``user`` and
    ``post``; without ``pre`` the state is the args dict itself. ``post(state)`` may return a
    JSON-able dict that is reported in the node's summary (``rpv.sink`` reports its checks).
    ``user=None`` makes a task that only takes part in synchronisation (``rpv.sync``).

    ``inline``: ``user`` may run on the node's event-loop thread instead of the worker
    thread — a bool, or a function of the node's args (as ``pre`` gets them) deciding per
    node. Only for a task whose per-frame work is short and bounded (a few vectorised
    passes over small frames: tens of microseconds), that never blocks or sleeps, and that
    does not need ``outputs.cancelled`` to stop early: while it runs the node receives and
    sends nothing, and the two thread hand-offs it saves (~25 us each here, and the GIL
    ping-pong) cost more than the work.

    ``args_model``: a pydantic model of the task's ``args`` (see :func:`check_args`);
    ``None`` accepts any args unchecked.
    """

    keyword: str
    user: UserFunc | None
    pre: PreFunc | None = None
    post: PostFunc | None = None
    doc: str = ""
    inline: bool | Callable[[dict[str, Any]], bool] = False
    args_model: type[BaseModel] | None = None


def check_args(definition: TaskDef, args: Mapping[str, Any], *, pc: int | None = None
               ) -> dict[str, Any]:
    """``args`` checked against ``definition.args_model``: the same dict, values coerced.

    Keys starting with ``_`` (``_pc``, ``_frames``, ...: added by the node) pass unchecked.
    Raises :class:`~rpv_async._exceptions.TaskError` (phase ``args``) whose message names
    the PC, the keyword and each wrong key: ``node 1 args: mocap.capture args.sourc:
    unknown argument (known: calibration, camera, ...)``.
    """
    model = definition.args_model
    if model is None:
        return dict(args)
    public = {k: v for k, v in args.items() if not str(k).startswith("_")}
    try:
        checked = model.model_validate(public)
    except ValidationError as exc:
        from rpv_async._exceptions import TaskError

        lines = [f"{definition.keyword} args.{key}: {what}"
                 for key, what in arg_errors(model, exc)]
        raise TaskError("; ".join(lines), node=pc, phase="args") from None
    return {**args, **{k: getattr(checked, k) for k in public}}


def arg_errors(model: type[BaseModel], exc: ValidationError) -> list[tuple[str, str]]:
    """``(key, what is wrong)`` for each wrong key of a task's args."""
    known = ", ".join(sorted(model.model_fields))
    found = []
    for err in exc.errors():
        key = ".".join(str(part) for part in err["loc"]) or "(args)"
        if err["type"] == "extra_forbidden":
            what = f"unknown argument (known: {known})"
        else:
            what = f"{err['msg']}, got {err.get('input')!r}"
        found.append((key, what))
    return found


_REGISTRY: dict[str, TaskDef] = {}
_LOCK = threading.Lock()


def task(
    keyword: str, *, pre: PreFunc | None = None, post: PostFunc | None = None
) -> Callable[[UserFunc], UserFunc]:
    """Register the decorated function as the ``user`` function of ``keyword``.

    Raises ``ValueError`` if another function is already registered under ``keyword``
    (re-registering the same function, e.g. on module reload, is allowed).
    """

    def decorate(user: UserFunc) -> UserFunc:
        register(TaskDef(keyword, user, pre, post, doc=(user.__doc__ or "").strip()))
        return user

    return decorate


def register(definition: TaskDef) -> None:
    """Add a :class:`TaskDef` to the registry (see :func:`task`)."""
    with _LOCK:
        old = _REGISTRY.get(definition.keyword)
        if old is not None and old.user is not definition.user and (
            getattr(old.user, "__qualname__", None) != getattr(definition.user, "__qualname__", 0)
        ):
            raise ValueError(f"task keyword {definition.keyword!r} is already registered")
        _REGISTRY[definition.keyword] = definition


def registered_tasks() -> dict[str, TaskDef]:
    """A snapshot of the registry (keyword → definition), built-ins included."""
    with _LOCK:
        return dict(_REGISTRY)


def resolve_task(keyword: str) -> TaskDef:
    """The task for a connection-file keyword.

    ``rpv.*`` are the built-ins; ``module:attr`` imports ``module`` and takes ``attr``,
    which may be a :class:`TaskDef`, a function registered with :func:`task`, or a plain user
    function. Raises ``LookupError`` naming the keyword when nothing matches.
    """
    with _LOCK:
        found = _REGISTRY.get(keyword)
    if found is not None:
        return found
    if ":" in keyword:
        module_name, _, attr = keyword.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise LookupError(f"task {keyword!r}: cannot import {module_name!r}: {exc}") from exc
        obj = getattr(module, attr, None)
        if obj is None:
            raise LookupError(f"task {keyword!r}: module {module_name!r} has no {attr!r}")
        if isinstance(obj, TaskDef):
            return obj
        with _LOCK:
            for definition in _REGISTRY.values():
                if definition.user is obj:
                    return definition
        if callable(obj):
            return TaskDef(keyword, obj)
        raise LookupError(f"task {keyword!r}: {attr!r} is not a task or a function")
    tried = _import_task_modules(keyword)
    with _LOCK:
        found = _REGISTRY.get(keyword)
        known = ", ".join(sorted(_REGISTRY)) or "none"
    if found is not None:
        return found
    package = keyword.rpartition(".")[0]
    hint = (f"; imported {', '.join(tried)}" if tried else
            f"; no module {package}.nodes or {package}.tasks to import" if package else "")
    raise LookupError(f"no task registered under keyword {keyword!r}{hint} (known: {known})")


def _import_task_modules(keyword: str) -> list[str]:
    """For a dotted keyword ``pkg.name`` not yet registered: import ``pkg.nodes`` and
    ``pkg.tasks`` (those that exist; registering is an import side effect), so a config can
    say ``mocap.capture`` instead of ``mocap.nodes:capture``. Returns what was imported or
    why an import failed, for the error message."""
    package, dot, _ = keyword.rpartition(".")
    if not dot or not all(part.isidentifier() for part in package.split(".")):
        return []
    tried: list[str] = []
    for sub in ("nodes", "tasks"):
        name = f"{package}.{sub}"
        try:
            if importlib.util.find_spec(name) is None:
                continue
        except (ImportError, ValueError):
            continue  # the package itself is missing
        try:
            importlib.import_module(name)
            tried.append(name)
        except ImportError as exc:
            tried.append(f"{name} (failed: {exc})")
    return tried


class FrameWindow(tuple):  # type: ignore[type-arg]
    """The k most recent due frames of one input, newest first (the paper's ``i_num``).

    Each item is an array; ``frames`` gives their frame numbers (same order). Frames that
    never arrived are absent, so ``len(window)`` may be < k near the start or after drops.
    """

    frames: tuple[int, ...]

    def __new__(cls, arrays: list[NDArray[Any]], frames: list[int]) -> FrameWindow:
        self = super().__new__(cls, arrays)
        self.frames = tuple(frames)
        return self


@dataclass(frozen=True)
class AsyncValue:
    """One async datum: the value, its sender's timestamp (seconds, CLOCK_MONOTONIC) and PC."""

    value: Any
    timestamp: float
    source: int


class Inputs(Mapping[str, Any]):
    """Sync inputs of one frame: name → read-only array (or :class:`FrameWindow`).

    Attributes: ``frame`` (the due frame number), ``meta`` (name → the due frame's
    ``FrameMeta``), ``incomplete`` (True when any due input was marked INCOMPLETE upstream),
    ``missing`` (name → the sources, as ``"PC.output"`` strings in ``from`` order, whose
    due frame is absent: a gathering input under ``data_missing`` with ``min_sources``
    proceeds without late cameras, and their items in the tuple are ``None``; inputs with
    nothing missing are not listed).
    """

    def __init__(self, frame: int, arrays: dict[str, Any], meta: dict[str, Any],
                 incomplete: bool, missing: dict[str, tuple[str, ...]] | None = None) -> None:
        self.frame = frame
        self._arrays = arrays
        self.meta = meta
        self.incomplete = incomplete
        self.missing: dict[str, tuple[str, ...]] = missing or {}

    def __getitem__(self, name: str) -> Any:
        return self._arrays[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._arrays)

    def __len__(self) -> int:
        return len(self._arrays)


class Outputs(Mapping[str, NDArray[Any]]):
    """Writable send buffers of one frame: name → array (shape/dtype from the connection file).

    The arrays are the buffers the DSM sends: no copy. ``cancelled`` becomes True when the
    node stopped waiting for this frame (its result will be discarded); ``send_async`` queues
    an async datum to every consumer of an async output and returns at once.
    """

    def __init__(self, frame: int, arrays: dict[str, NDArray[Any]],
                 send_async: Callable[[str, Any], None], cancel_event: threading.Event) -> None:
        self.frame = frame
        self._arrays = arrays
        self._send_async = send_async
        self._cancel = cancel_event
        self.skipped = False
        self.skip_reason = "skipped_by_task"

    def __getitem__(self, name: str) -> NDArray[Any]:
        return self._arrays[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._arrays)

    def __len__(self) -> int:
        return len(self._arrays)

    @property
    def cancelled(self) -> bool:
        """True once the node has given up on this frame (poll it in long loops)."""
        return self._cancel.is_set()

    def wait_cancelled(self, timeout: float) -> bool:
        """Block up to ``timeout`` seconds until the node gives up on this frame; True if it
        did. One wake-up instead of a polling loop (for tasks that wait for something)."""
        return self._cancel.wait(max(0.0, timeout))

    def send_async(self, name: str, value: Any) -> None:
        """Send ``value`` (an array or a msgpack-able object) on async output ``name``."""
        self._send_async(name, value)

    def skip(self, reason: str = "skipped_by_task") -> None:
        """Do not send this frame's outputs (counted as ``dropped:<reason>``, by default
        ``dropped:skipped_by_task``; a task's own reason, e.g. a fault injection's, keeps
        its drops apart in the counters). ``reason``: lower-case letters, digits and
        ``_``."""
        if not (reason and reason.replace("_", "").isalnum() and reason.islower()
                and reason.isascii()):
            raise ValueError(f"skip: reason must be lower-case letters, digits and '_', "
                             f"got {reason!r}")
        self.skipped = True
        self.skip_reason = reason


class AsyncInputs(Mapping[str, Any]):
    """Latest async values: name → :class:`AsyncValue` | None, or a tuple of the k latest."""

    def __init__(self, values: dict[str, Any]) -> None:
        self._values = values

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)


def readonly(array: NDArray[Any]) -> NDArray[Any]:
    """A read-only view of ``array`` (inputs must not be written by the consumer)."""
    view = array.view()
    view.flags.writeable = False
    return view


def encode_value(value: Any) -> Any:
    """Async payloads: ndarrays travel as ``{"__nd__": [shape, dtype, bytes]}``."""
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        return {"__nd__": [list(arr.shape), arr.dtype.str, arr.tobytes()]}
    return value


def decode_value(value: Any) -> Any:
    """The inverse of :func:`encode_value` (a read-only array for ``__nd__``)."""
    if isinstance(value, dict) and "__nd__" in value:
        shape, dtype, data = value["__nd__"]
        return np.frombuffer(data, dtype=np.dtype(dtype)).reshape(shape)
    return value

"""Tiny per-frame / per-tile functions for the parallel-form examples (``configs/examples``).

A *frame function* takes one array and returns an array (``fn(x, **params) -> y``); the
built-in tasks ``rpv.apply``, and through it the spatial workers, call it by name:
``args: {fn: box3}`` for the ones below, or ``args: {fn: my.module:my_function}`` for any
importable function. They are pure (no state between frames) so every parallel layout of the
same work gives the same bytes, frame by frame.

* :func:`box3` — 3x3 box blur (reach 1 pixel: tiles need ``margin >= 1``), integer-exact.
* :func:`gradient` — |dx| + |dy| with neighbours (reach 1).
* :func:`invert` — ``255 - x`` (reach 0).
* :func:`blur_edges` — ``gradient(box3(x))`` (reach 2): the pipeline example on one node.
* :func:`heavy` — ``iterations`` passes of :func:`box3` (reach ``iterations``), repeated
  ``rounds`` times: a CPU-bound load for scaling benchmarks, cost proportional to pixels.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["FUNCTIONS", "blur_edges", "box3", "gradient", "heavy", "invert", "noise", "resolve_function"]

FrameFunction = Callable[..., NDArray[Any]]


def _padded(x: NDArray[Any]) -> NDArray[np.int32]:
    # Edge padding keeps the output shape and matches rpv.split's margins outside the frame.
    pad = [(1, 1), (1, 1)] + [(0, 0)] * (x.ndim - 2)
    return np.pad(x.astype(np.int32), pad, mode="edge")


def box3(x: NDArray[Any]) -> NDArray[Any]:
    """3x3 box blur of an image (rows, cols, ...), rounded down; same shape and dtype."""
    p = _padded(x)
    h, w = x.shape[:2]
    acc = np.zeros(p[1:-1, 1:-1].shape, np.int32)
    for dr in range(3):
        for dc in range(3):
            acc += p[dr:dr + h, dc:dc + w]
    return (acc // 9).astype(x.dtype)


def gradient(x: NDArray[Any]) -> NDArray[Any]:
    """|x[r, c+1] - x[r, c-1]| + |x[r+1, c] - x[r-1, c]|, halved and clipped to the dtype."""
    p = _padded(x)
    dx = np.abs(p[1:-1, 2:] - p[1:-1, :-2])
    dy = np.abs(p[2:, 1:-1] - p[:-2, 1:-1])
    info = np.iinfo(x.dtype) if np.issubdtype(x.dtype, np.integer) else None
    out = (dx + dy) // 2
    if info is not None:
        out = np.clip(out, info.min, info.max)
    return out.astype(x.dtype)


def invert(x: NDArray[Any]) -> NDArray[Any]:
    """255 - x for uint8 images (``~x`` for other integer types)."""
    return np.invert(x)


def heavy(x: NDArray[Any], iterations: int = 2, rounds: int = 1) -> NDArray[Any]:
    """``iterations`` passes of :func:`box3` (reach ``iterations`` pixels), computed ``rounds``
    times over: CPU-bound, cost proportional to ``x.size * iterations * rounds``. ``rounds``
    sets the cost without widening the reach (a stand-in for a costly per-pixel filter)."""
    out = x
    for _ in range(max(1, int(rounds))):
        out = x
        for _ in range(int(iterations)):
            out = box3(out)
    return out


def noise(seed: int, frame: int, shape: tuple[int, ...]) -> NDArray[np.uint8]:
    """Deterministic uint8 noise of ``shape`` for camera ``seed`` and frame ``frame``."""
    rng = np.random.default_rng([int(seed), int(frame)])
    return rng.integers(0, 256, size=shape, dtype=np.uint8)


def blur_edges(x: NDArray[Any]) -> NDArray[Any]:
    """``gradient(box3(x))``: the two stages of the pipeline example in one call."""
    return gradient(box3(x))


FUNCTIONS: dict[str, FrameFunction] = {"box3": box3, "gradient": gradient, "invert": invert,
                                       "heavy": heavy, "blur_edges": blur_edges}


def resolve_function(name: str) -> FrameFunction:
    """A frame function by short name (:data:`FUNCTIONS`) or ``module:function``.

    Raises ``ValueError`` naming the function and what is known when nothing matches.
    """
    if name in FUNCTIONS:
        return FUNCTIONS[name]
    if ":" in name:
        import importlib

        module_name, _, attr = name.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise ValueError(f"frame function {name!r}: cannot import {module_name!r}: "
                             f"{exc}") from exc
        fn = getattr(module, attr, None)
        if not callable(fn):
            raise ValueError(f"frame function {name!r}: {module_name!r} has no function "
                             f"{attr!r}")
        return fn  # type: ignore[no-any-return]
    raise ValueError(f"unknown frame function {name!r}: use one of "
                     f"{', '.join(sorted(FUNCTIONS))} or module:function")

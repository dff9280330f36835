"""A user task module for the registry tests (``module:function`` keywords)."""

from __future__ import annotations

from typing import Any


def double(inputs: Any, outputs: Any, async_inputs: Any, state: Any) -> None:
    """Writes twice its input."""
    for arr in outputs.values():
        arr[...] = 2 * next(iter(inputs.values()))

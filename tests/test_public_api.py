"""The packages' public API: sorted ``__all__`` and every name importable."""

from __future__ import annotations

import importlib

import pytest


@pytest.mark.parametrize("name", ["rpv_async", "mocap"])
def test_all_is_sorted_and_importable(name: str) -> None:
    module = importlib.import_module(name)
    exported = list(module.__all__)
    assert exported == sorted(exported), f"{name}.__all__ is not sorted"
    for attr in exported:
        assert hasattr(module, attr), f"{name}.__all__ names missing {attr!r}"


def test_rpv_async_never_imports_mocap_or_cv2() -> None:
    # Layering rule: the runtime knows nothing of the application or of OpenCV.
    import pathlib

    root = pathlib.Path(importlib.import_module("rpv_async").__file__).parent
    for path in root.rglob("*.py"):
        text = path.read_text()
        for banned in ("import mocap", "from mocap", "import cv2", "from cv2"):
            assert banned not in text, f"{path} contains {banned!r}"

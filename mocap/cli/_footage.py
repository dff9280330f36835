"""Recorded footage as the offline commands take it (``train-color --auto``, ``background
choose``): video files, image folders, ``%d`` patterns or globs, and session folders.
"""

from __future__ import annotations

from collections.abc import Sized
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from mocap.studio import FrameSource


def footage(specs: list[str], what: str) -> list[tuple[str, str]]:
    """``(name, location)`` per recording: a session folder (one with a calibration.toml)
    gives its cameras' videos (whatever its ``[videos]`` name: files, image folders,
    patterns), anything else is one source as ``open_source`` reads it (video file, image
    folder, glob or ``%d`` pattern), named by its file stem or folder name. ``what`` names
    the argument in the error for a spec that is none of these."""
    out: list[tuple[str, str]] = []
    for spec in specs:
        path = Path(spec)
        if path.is_dir() and (path / "calibration.toml").is_file():
            from mocap.studio import load_session

            session = load_session(path)
            out += [(name, str(loc)) for name, loc in session.videos.items()]
        elif path.exists() or "%" in spec or any(ch in spec for ch in "*?["):
            out.append((path.stem if path.is_file() else path.name or spec, spec))
        else:
            raise FileNotFoundError(
                f"{what}: {spec!r} is no video file, image folder, image pattern or session "
                f"folder (one with a calibration.toml)"
            )
    return out


def open_recording(location: str) -> tuple[FrameSource, int]:
    """The recording at ``location`` opened at its own frame size in BGR, and its frame
    count. Raises ``ValueError`` for a live source (a camera or stream has no frames to
    go over) and for an empty one."""
    from mocap.studio import FrameSpec, open_source

    with open_source(location) as probe:  # native size: the first frame, unconverted
        native = probe.native_size()
    src = open_source(location, FrameSpec(native[0], native[1], "bgr"))
    if not isinstance(src, Sized):
        src.close()
        raise ValueError(f"{src.describe()}: a live source; record it first (a video file "
                         f"or an image folder)")
    n = len(src)
    if n < 1:
        src.close()
        raise ValueError(f"{src.describe()}: no frames")
    return src, n

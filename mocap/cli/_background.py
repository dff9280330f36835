"""``mocap background``: the empty room per camera, for footage that has no frame of it.

    mocap background choose SESSION_DIR              # -> SESSION_DIR/background/<cam>.png
    mocap background choose cam1.mp4 cam2.mp4 -o DIR # -> DIR/cam1.png, DIR/cam2.png
    mocap background choose cam1/ cam2/ -o DIR       # image folders (or %04d patterns)
    mocap background record rtsp://cam1/stream -o cam01.png --size 240x426 --frames 30

``choose`` estimates each video's background with the person excluded
(``mocap.track2d.estimate_background``), then scores every frame by the share of its pixels
that differ from that estimate (light gain divided out; the part no sampled frame showed
uncovered, filled in, is not scored): frames under ``--max-share`` are
ones the subject has stepped out of, and the background is their per-pixel median. With
no such frame the estimate itself is written, and the command says so. ``record`` reads
``--frames`` frames from a live source (device index, stream URL, video or image folder)
while the room is empty and writes their median, warning when something moved.

Both write ``background.json`` beside the images: per camera what was done and its
quality figures, which ``mocap run`` copies into its report.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mocap.cli import add_command
from mocap.cli._footage import footage, open_recording


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = add_command(subparsers, "background",
                    "choose or record empty-room frames (the background) per camera", __doc__)
    sub = p.add_subparsers(dest="action", required=True)
    c = sub.add_parser("choose", help="find frames the subject stepped out of, else estimate")
    c.add_argument("inputs", nargs="+", metavar="SESSION_DIR | VIDEO",
                   help="a session folder, or one recording per camera: video files, image "
                        "folders or patterns (cam1/%%04d.png)")
    c.add_argument("-o", "--output", metavar="DIR",
                   help="folder for <camera>.png (default SESSION_DIR/background)")
    c.add_argument("--max-share", type=float, default=0.002,
                   help="a frame with less than this share of pixels unlike the estimate "
                        "shows the empty room (default 0.002)")
    c.add_argument("--sample", type=int, default=40,
                   help="frames spread over each video for the estimate (default 40)")
    c.set_defaults(func=run_choose)
    r = sub.add_parser("record", help="record the empty room from a live source")
    r.add_argument("source", help="device index, stream URL, video file or image folder")
    r.add_argument("-o", "--output", required=True, help="image to write (.png)")
    r.add_argument("--size", default="320x240", metavar="WxH",
                   help="frame size to capture (default 320x240)")
    r.add_argument("--frames", type=int, default=30, help="frames to record (default 30)")
    r.set_defaults(func=run_record)


def _inputs(specs: list[str], output: str | None) -> tuple[list[tuple[str, str]], Path]:
    """The recordings to choose from (``mocap.cli._footage``) and the output folder: a
    single session folder's own ``background/`` unless ``-o`` says otherwise."""
    pairs = footage(specs, "background choose")
    if output is not None:
        return pairs, Path(output)
    if len(specs) == 1 and (Path(specs[0]) / "calibration.toml").is_file():
        return pairs, Path(specs[0]) / "background"
    raise ValueError("background choose: give -o DIR unless the input is one session folder")


def choose(location: str | Path, *, max_share: float,
           sample: int) -> tuple[np.ndarray, dict[str, Any]]:
    """The background of one recording (a video file, an image folder or pattern) and what
    was done (see the module docstring)."""
    from mocap.track2d import estimate_background, foreground_share
    from mocap.track2d._bgestimate import frame_gains

    src, n = open_recording(str(location))
    with src:
        spread = [src.read(int(i)).copy() for i in np.linspace(0, n - 1, min(n, sample))]
        est = estimate_background(spread)
        empty: list[np.ndarray] = []
        scores = np.empty(n)
        for t in range(n):
            frame = src.read(t)
            scores[t] = foreground_share([frame], est.image, est.covered)[0]
            if scores[t] < max_share and len(empty) < 60:
                empty.append(frame.copy())
    info: dict[str, Any] = {"frames_scored": n, "best_share": round(float(scores.min()), 5)}
    if empty:
        stack = np.stack(empty)
        gains = frame_gains(stack, est.image)
        norm = stack.astype(np.float32) / gains[:, None, None, :]
        image = np.clip(np.rint(np.median(norm, axis=0)), 0, 255).astype(np.uint8)
        chosen = [int(t) for t in np.flatnonzero(scores < max_share)]
        info.update(method=f"chosen: median of {len(empty)} frames without the person",
                    chosen_frames=chosen[:60], covered_share=0.0, residual=None,
                    warnings=[] if len(empty) >= 3 else
                    [f"only {len(empty)} frame(s) without the person"])
        return image, info
    info.update(est.quality())
    info["method"] = ("estimated with the person excluded: no frame shows the empty room "
                      f"(best {100 * info['best_share']:.1f} % of pixels unlike it)")
    return est.image, info


def run_choose(args: argparse.Namespace) -> int:
    if not 0 < args.max_share < 1:
        raise ValueError(f"--max-share: expected a share in (0, 1), got {args.max_share}")
    if args.sample < 3:
        raise ValueError(f"--sample: need at least 3 frames, got {args.sample}")
    pairs, out = _inputs(args.inputs, args.output)
    out.mkdir(parents=True, exist_ok=True)
    cameras: dict[str, Any] = {}
    for name, location in pairs:
        image, info = choose(location, max_share=args.max_share, sample=args.sample)
        path = out / f"{name}.png"
        if not cv2.imwrite(str(path), image):
            raise ValueError(f"cannot write {path}")
        cameras[name] = info
        print(f"{path}: {info['method']}", file=sys.stderr)
        for warning in info.get("warnings", []):
            print(f"WARNING: {name}: {warning}", file=sys.stderr)
    (out / "background.json").write_text(json.dumps({"cameras": cameras}, indent=2) + "\n")
    print(out)
    return 0


def run_record(args: argparse.Namespace) -> int:
    from mocap.cli._synth import _size
    from mocap.studio import FrameSpec, open_source
    from mocap.track2d import foreground_share

    if args.frames < 1:
        raise ValueError(f"--frames: expected a positive count, got {args.frames}")
    w, h = _size(args.size)
    with open_source(args.source, FrameSpec(w, h, "bgr")) as src:
        frames = [src.read(t).copy() for t in range(args.frames)]
    image = np.median(np.stack(frames), axis=0).astype(np.uint8)
    shares = foreground_share(frames, image)
    info: dict[str, Any] = {
        "method": f"recorded: median of {len(frames)} frames of {args.source}",
        "covered_share": 0.0, "residual": None,
        "max_foreground_share": round(float(shares.max()), 5), "warnings": [],
    }
    if shares.max() > 0.002:
        info["warnings"].append(
            f"something moved while recording ({100 * shares.max():.1f} % of a frame "
            "unlike the median): record again with the room empty")
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), image):
        raise ValueError(f"cannot write {out}")
    notes = out.parent / "background.json"
    doc = json.loads(notes.read_text()) if notes.is_file() else {"cameras": {}}
    doc.setdefault("cameras", {})[out.stem] = info
    notes.write_text(json.dumps(doc, indent=2) + "\n")
    for warning in info["warnings"]:
        print(f"WARNING: {warning}", file=sys.stderr)
    print(out)
    return 0

"""``mocap synth --cameras 6 --motion turn --frames 300 -o DIR``: write a synthetic session.

Renders the seeded synthetic studio (mocap.studio) into a session folder:
``calibration.toml``, one video per camera (``cam01.mp4`` ...; FFV1, lossless, by
default), ``ground_truth.json``, ``session.toml``, the empty room per camera
(``background/cam01.png`` ...) and the skin colour model fitted on the true skin masks
(``skin.toml``, eqs. 1-2). ``--masks`` adds the part-id videos
under ``parts/``; ``--stills N`` writes every N-th frame of every camera as PNG with its
skin mask (``stills/images``, ``stills/masks``), ready for ``mocap train-color``.

Hard subjects (issue 14): ``--sleeves short``, ``--bare-torso``, ``--shorts``,
``--barefoot``, ``--bystander``, ``--light-drift A``, ``--no-background`` (no empty-room
frame), ``--size WxH``; ``--hard`` turns all of them on together and defaults to 4 portrait
240x426 cameras at 60 fps in lossy ``mp4v``, with no skin model and no skin masks (what a
user's own footage gives); explicit ``--cameras/--fps/--codec/--size`` still win.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from mocap._progress import Progress
from mocap.cli import add_command


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from mocap.studio import DEFAULT_CODEC, MOTIONS

    p = add_command(subparsers, "synth",
                    "render a synthetic multi-camera session with ground truth", __doc__)
    p.add_argument("-o", "--output", required=True, help="session folder to write")
    p.add_argument("--cameras", type=int, default=None,
                   help="number of cameras, 2-8 (default 6; 4 with --hard)")
    p.add_argument("--motion", default="turn",
                   help=f"motion script ({', '.join(MOTIONS)}) or a .bvh file (default turn)")
    p.add_argument("--frames", type=int, default=300, help="frames to render (default 300)")
    p.add_argument("--fps", type=float, default=None,
                   help="frame rate (default 30; 60 with --hard)")
    p.add_argument("--seed", type=int, default=0, help="subject, looks, noise, motion (default 0)")
    p.add_argument("--noise", type=float, default=2.0,
                   help="sensor noise sigma in grey levels (default 2)")
    p.add_argument("--codec", default=None,
                   help=f"video fourcc (default {DEFAULT_CODEC}, lossless; mp4v is lossy and "
                        "the default with --hard)")
    p.add_argument("--size", default=None, metavar="WxH",
                   help="image size (default 320x240; 240x426 with --hard)")
    p.add_argument("--mark", action="store_true",
                   help="stamp the frame number into the bottom-left corner of each frame")
    p.add_argument("--masks", action="store_true", help="also write part-id videos (parts/)")
    p.add_argument("--stills", type=int, default=0, metavar="N",
                   help="also write every N-th frame as PNG plus skin mask (stills/)")
    p.add_argument("--barefoot", action="store_true", help="skin-coloured feet")
    p.add_argument("--sleeves", choices=("long", "short"), default=None,
                   help="long (default) or short sleeves (bare forearms; short with --hard)")
    p.add_argument("--bare-torso", action="store_true", help="no shirt: torso and arms bare")
    p.add_argument("--shorts", action="store_true", help="bare lower legs")
    p.add_argument("--bystander", action="store_true",
                   help="a second person standing still behind the subject in two views")
    p.add_argument("--light-drift", type=float, default=None, metavar="A",
                   help="lighting that drifts by +-A (0.1 = 10 %%; default 0, 0.08 with --hard)")
    p.add_argument("--no-background", dest="background", action="store_false",
                   help="write no empty-room frames (background/)")
    p.add_argument("--hard", action="store_true",
                   help="all of the hard-subject options at once (see above)")
    p.add_argument("--no-skin-model", dest="skin_model", action="store_false",
                   help="do not fit skin.toml (the eq. 1-2 model from the true skin masks)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size: expected WxH such as 240x426, got {text!r}") from None
    if w <= 0 or h <= 0 or w % 2:
        raise ValueError(f"--size: width and height must be positive, the width even "
                         f"(YUYV), got {text!r}")
    return w, h


def _apply_hard(args: argparse.Namespace) -> None:
    """Fill the unset options: ``--hard``'s choices, else the ordinary defaults."""
    from mocap.studio import DEFAULT_CODEC

    hard = bool(args.hard)
    if hard:
        args.barefoot = args.bare_torso = args.shorts = args.bystander = True
        args.background = False
        args.skin_model = False
        if args.stills:
            raise ValueError("--hard: a hard session has no skin masks; leave out --stills")
    defaults = {"cameras": (6, 4), "fps": (30.0, 60.0), "codec": (DEFAULT_CODEC, "mp4v"),
                "size": ("320x240", "240x426"), "sleeves": ("long", "short"),
                "light_drift": (0.0, 0.08)}
    for key, (plain, with_hard) in defaults.items():
        if getattr(args, key) is None:
            setattr(args, key, with_hard if hard else plain)


def run(args: argparse.Namespace) -> int:
    from mocap.studio import MOTIONS, Studio, write_session

    _apply_hard(args)
    size = _size(args.size)
    if args.frames <= 0:
        raise ValueError(f"--frames: expected a positive count, got {args.frames}")
    if not 2 <= args.cameras <= 8:
        raise ValueError(f"--cameras: expected 2 to 8, got {args.cameras}")
    motion: object = args.motion
    if args.motion not in MOTIONS:
        path = Path(args.motion)
        if path.suffix.lower() != ".bvh":
            raise ValueError(f"--motion: expected one of {', '.join(MOTIONS)} or a .bvh file, "
                             f"got {args.motion!r}")
        from mocap.studio import BvhMotion

        motion = BvhMotion.from_file(path, fps=args.fps)
    studio = Studio(args.cameras, motion, args.seed, frames=args.frames, fps=args.fps,
                    noise=args.noise, mark=args.mark, barefoot=args.barefoot,
                    sleeves=args.sleeves, bare_torso=args.bare_torso, shorts=args.shorts,
                    bystander=args.bystander, light_drift=args.light_drift, size=size)
    start = time.perf_counter()
    bar = Progress(args.frames, "mocap synth", enabled=not args.quiet)

    def progress(t: int) -> None:
        bar.update(t + 1 - bar.count)

    with bar:
        out = write_session(studio, args.output, codec=args.codec, masks=args.masks,
                            progress=progress, background=args.background)
    if args.stills > 0:
        images, masks = out / "stills" / "images", out / "stills" / "masks"
        images.mkdir(parents=True, exist_ok=True)
        masks.mkdir(parents=True, exist_ok=True)
        for t in range(0, args.frames, args.stills):
            for c, name in enumerate(studio.cameras.names):
                view = studio.render(c, t)
                cv2.imwrite(str(images / f"{name}_{t:06d}.png"), view.bgr)
                cv2.imwrite(str(masks / f"{name}_{t:06d}.png"),
                            view.skin_mask.astype(np.uint8) * 255)
    if args.skin_model:
        # The tracker's skin model, fitted on three frames of every camera with the true
        # masks, so a replay of this session needs nothing else (what mocap train-color does).
        from mocap.track2d import SkinModel

        frames = sorted({0, args.frames // 3, (2 * args.frames) // 3})
        views = [studio.render(c, t) for c in range(len(studio.cameras)) for t in frames]
        SkinModel.fit([v.bgr for v in views], [v.skin_mask for v in views]).save(
            out / "skin.toml")
    if not args.quiet:
        elapsed = time.perf_counter() - start
        print(f"wrote {out}: {args.cameras} cameras x {args.frames} frames "
              f"({studio.motion_name}, seed {args.seed}, {args.codec}) in {elapsed:.1f} s",
              file=sys.stderr)
    return 0

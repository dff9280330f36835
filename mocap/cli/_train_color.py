"""``mocap train-color IMAGES MASKS -o skin.toml``: fit the skin colour model (eqs. 1-2).

IMAGES and MASKS are each an image file, a folder (its image files in name order) or a glob
pattern; the n-th mask labels the n-th image (non-zero = skin). The command fits the six
coefficients of eq. 1 by least squares, chooses the eq. 2 threshold for the requested hit
rate, writes the model as TOML and prints the hit and false-alarm rates on the training
images (and on held-out pairs with ``--holdout``).

``mocap train-color --auto VIDEOS... -o skin.toml`` needs no masks: each video's background
is estimated with the person excluded (or read from ``--background DIR/<video stem>.png``),
the person's silhouettes in frames spread over the videos seed a generic skin prior in
normalised rg, and eqs. 1-2 are fitted and iterated on the footage's own skin
(``mocap.track2d.fit_auto``). VIDEOS are video files, image folders, image patterns
(``cam1/%04d.jpg``, globs) or session folders (their cameras' videos). The
quality figures go into the TOML's ``[auto]`` table and are printed, with warnings.
"""

from __future__ import annotations

import argparse
import glob
import json
import sys
from pathlib import Path
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

from mocap.cli import add_command
from mocap.cli._footage import footage, open_recording

_IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm"}


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = add_command(subparsers, "train-color",
                    "fit the skin colour model (eqs. 1-2) from images and skin masks", __doc__)
    p.add_argument("inputs", nargs="+", metavar="IMAGES MASKS | VIDEOS",
                   help="image file, folder or glob pattern, then mask file, folder or glob "
                        "(non-zero = skin); with --auto: video files, image folders or "
                        "patterns, or session folders")
    p.add_argument("--auto", action="store_true",
                   help="no masks: self-train from the footage (see above)")
    p.add_argument("--frames", type=int, default=8, metavar="N",
                   help="--auto: frames per video to train on (default 8)")
    p.add_argument("--background", metavar="DIR",
                   help="--auto: background images DIR/<video stem>.png (default: estimate)")
    p.add_argument("-o", "--output", required=True, help="skin model to write (.toml)")
    p.add_argument("--hit-rate", type=float, default=0.97,
                   help="share of training skin pixels the threshold accepts (default 0.97)")
    p.add_argument("--min-intensity", type=float, default=25.0,
                   help="pixels darker than this mean grey level are never skin (default 25)")
    p.add_argument("--holdout", type=int, default=0,
                   help="keep the last N pairs out of the fit and report on them")
    p.set_defaults(func=run)


def _expand(spec: str, what: str) -> list[Path]:
    path = Path(spec)
    if path.is_dir():
        files = sorted(f for f in path.iterdir() if f.suffix.lower() in _IMAGE_SUFFIXES)
    elif path.is_file():
        files = [path]
    else:
        files = [Path(f) for f in sorted(glob.glob(spec))]
    if not files:
        raise FileNotFoundError(f"{what}: no image files match {spec!r}")
    return files


def _read(path: Path, flags: int) -> NDArray[np.uint8]:
    img = cv2.imread(str(path), flags)
    if img is None:
        raise ValueError(f"{path}: cannot read this image")
    return cast(NDArray[np.uint8], img)


def _spread_frames(location: str, count: int) -> tuple[list[NDArray[np.uint8]], int, str]:
    """Up to ``count`` frames spread evenly over a recording, at its own size, in BGR;
    with the recording's frame count and a description for messages."""
    src, n = open_recording(location)
    with src:
        picks = np.unique(np.linspace(0, n - 1, min(n, count)).astype(int))
        return [src.read(int(i)).copy() for i in picks], n, src.describe()


def run_auto(args: argparse.Namespace) -> int:
    from mocap.track2d import BackgroundModel, estimate_background, fit_auto

    if args.frames < 1:
        raise ValueError(f"--frames: expected a positive count, got {args.frames}")
    frames, silhouettes, backgrounds = [], [], []
    for name, location in footage(args.inputs, "VIDEOS"):
        spread, n, what = _spread_frames(location, 40)
        if args.background:
            png = Path(args.background) / f"{name}.png"
            bg = _read(png, cv2.IMREAD_COLOR)
            source = f"given {png}"
        else:
            est = estimate_background(spread)
            bg = est.image
            source = f"estimated, {100 * est.covered_share:.1f} % never seen uncovered"
        model = BackgroundModel(bg)
        picks = np.linspace(0, len(spread) - 1, min(args.frames, len(spread))).astype(int)
        for i in picks:
            frames.append(spread[i])
            silhouettes.append(model.subtract(spread[i]).mask)
        backgrounds.append(bg)
        print(f"{what}: {n} frames, background {source}", file=sys.stderr)
    skin, quality = fit_auto(frames, silhouettes, backgrounds=backgrounds,
                             hit_rate=args.hit_rate)
    lines = [skin.to_toml(), "# how the model was trained (mocap train-color --auto)", "[auto]"]
    for key, value in quality.items():
        lines.append(f"{key} = {json.dumps(value)}")
    Path(args.output).write_text("\n".join(lines) + "\n")
    c = skin.coefficients
    print(f"wrote {args.output}: R = {c[0]:.3g} i^2 + {c[1]:.4g} i, "
          f"G = {c[2]:.3g} i^2 + {c[3]:.4g} i, B = {c[4]:.3g} i^2 + {c[5]:.4g} i, "
          f"threshold {skin.threshold:.3g}")
    fa = quality["background_false_alarm"]
    print(f"{quality['seed_pixels']} seed pixels; skin is {100 * quality['skin_share_of_silhouette']:.1f} % "
          f"of the silhouettes; false alarms on the backgrounds {100 * fa:.2f} %")
    for warning in quality["warnings"]:
        print(f"WARNING: {warning}", file=sys.stderr)
    return 0


def run(args: argparse.Namespace) -> int:
    from mocap.track2d import SkinModel

    if args.auto:
        return run_auto(args)
    if len(args.inputs) != 2:
        raise ValueError(f"train-color: expected IMAGES MASKS (or --auto VIDEOS...), got "
                         f"{len(args.inputs)} arguments")
    images = _expand(args.inputs[0], "IMAGES")
    masks = _expand(args.inputs[1], "MASKS")
    if len(images) != len(masks):
        raise ValueError(f"got {len(images)} images but {len(masks)} masks; they pair up in order")
    if not 0.0 < args.hit_rate <= 1.0:
        raise ValueError(f"--hit-rate: must be in (0, 1], got {args.hit_rate}")
    if not 0 <= args.holdout < len(images):
        raise ValueError(f"--holdout: must be in [0, {len(images) - 1}], got {args.holdout}")
    bgr = [_read(p, cv2.IMREAD_COLOR) for p in images]
    lab = [_read(p, cv2.IMREAD_GRAYSCALE) for p in masks]
    for p, img, m in zip(images, bgr, lab, strict=True):
        if img.shape[:2] != m.shape[:2]:
            raise ValueError(f"{p}: image is {img.shape[:2]}, its mask {m.shape[:2]}")
    n_fit = len(images) - args.holdout
    model = SkinModel.fit(
        bgr[:n_fit], lab[:n_fit], hit_rate=args.hit_rate, min_intensity=args.min_intensity
    )
    model.save(args.output)
    c = model.coefficients
    print(f"wrote {args.output}: R = {c[0]:.3g} i^2 + {c[1]:.4g} i, "
          f"G = {c[2]:.3g} i^2 + {c[3]:.4g} i, B = {c[4]:.3g} i^2 + {c[5]:.4g} i, "
          f"threshold {model.threshold:.3g}")
    print(f"training ({n_fit} images): {model.evaluate(bgr[:n_fit], lab[:n_fit])}")
    if args.holdout:
        print(f"held out ({args.holdout} images): "
              f"{model.evaluate(bgr[n_fit:], lab[n_fit:])}")
    return 0

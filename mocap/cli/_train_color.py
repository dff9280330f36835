"""``mocap train-color IMAGES MASKS -o skin.toml``: fit the skin colour model (eqs. 1-2).

IMAGES and MASKS are each an image file, a folder (its image files in name order) or a glob
pattern; the n-th mask labels the n-th image (non-zero = skin). The command fits the six
coefficients of eq. 1 by least squares, chooses the eq. 2 threshold for the requested hit
rate, writes the model as TOML and prints the hit and false-alarm rates on the training
images (and on held-out pairs with ``--holdout``).
"""

from __future__ import annotations

import argparse
import glob
from pathlib import Path
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

_IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm"}


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "train-color",
        help="fit the skin colour model (eqs. 1-2) from images and skin masks",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("images", help="image file, folder or glob pattern")
    p.add_argument("masks", help="mask file, folder or glob pattern (non-zero = skin)")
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


def run(args: argparse.Namespace) -> int:
    from mocap.track2d import SkinModel

    images = _expand(args.images, "IMAGES")
    masks = _expand(args.masks, "MASKS")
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

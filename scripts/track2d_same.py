#!/usr/bin/env python
"""Record, or compare against a record, everything ``mocap.track2d.Tracker.update`` returns
on studio frames: a check that a change meant to preserve behaviour does.

Runs one tracker per camera over studio motions (6 cameras, ground-truth predictions and
visibility as the integration node would give them, and a second pass with no predictions),
and stores every ``Observation2D`` field, the silhouette's box and area and the background
model at the end. ``--save FILE`` writes them (``.npz``); ``--against FILE`` compares
(NaN equals NaN) and prints, per field, the largest difference and how many frames differ;
exit status 1 when anything differs beyond ``--tol`` (default 0: bit-identical).

    PYTHONPATH=/old/tree python scripts/track2d_same.py --save /tmp/before.npz
    python scripts/track2d_same.py --against /tmp/before.npz
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from mocap.studio import Studio
from mocap.track2d import BackgroundModel, SkinModel, Tracker

FIELDS = ("positions", "covariances", "areas", "confidence", "visible", "occluded")


def record(motions: list[str], frames: int, seed: int) -> dict[str, np.ndarray]:
    out: dict[str, list[np.ndarray]] = {}

    def put(key: str, value: object) -> None:
        out.setdefault(key, []).append(np.asarray(value, dtype=np.float64))

    for motion in motions:
        st = Studio(cameras=6, motion=motion, seed=seed, frames=frames)
        views = [st.render(c, 3) for c in range(6)]
        skin = SkinModel.fit([v.bgr for v in views], [v.skin_mask for v in views])
        truth = [st.ground_truth(f) for f in range(frames)]
        for cam in range(6):
            images = [st.render(cam, f).yuyv for f in range(frames)]
            for given in (True, False):
                tracker = Tracker(skin, BackgroundModel(st.background(cam), noise=3.5))
                for f, image in enumerate(images):
                    if given:
                        obs = tracker.update(image, truth[f].uv[cam], truth[f].visible[cam])
                    else:
                        obs = tracker.update(image)
                    for name in FIELDS:
                        put(name, getattr(obs, name))
                    put("bbox", obs.bbox if obs.bbox is not None else (-1, -1, -1, -1))
                    contour = np.concatenate([c.reshape(-1, 2) for c in obs.contours])
                    put("contour_sum", [len(contour), float(np.abs(contour).sum())])
                    sil = tracker.last_silhouette
                    put("silhouette", (sil.area, int(sil.mask.sum())) if sil else (0, 0))
                put("background_end", tracker.background.background.astype(np.float64).sum())
    return {k: np.stack(v) for k, v in out.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--motions", nargs="+", default=["turn", "cross", "walk"])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save", type=Path)
    ap.add_argument("--against", type=Path)
    ap.add_argument("--tol", type=float, default=0.0)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    now = record(args.motions, args.frames, args.seed)
    if args.save:
        np.savez_compressed(args.save, **now)
        print(f"saved {args.save}: {len(now['positions'])} observations")
    if not args.against:
        return 0
    old = dict(np.load(args.against))
    worst = 0.0
    for key in sorted(set(old) | set(now)):
        if key not in old or key not in now or old[key].shape != now[key].shape:
            print(f"{key:16s} missing or shape differs")
            worst = np.inf
            continue
        a, b = old[key], now[key]
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        diff = np.where(same, 0.0, np.abs(np.nan_to_num(a - b, nan=np.inf)))
        rows = int((~same).reshape(len(a), -1).any(axis=1).sum())
        largest = float(diff.max()) if diff.size else 0.0
        worst = max(worst, largest)
        print(f"{key:16s} rows differing {rows:5d} / {len(a)}, largest difference {largest:.3g}")
    print("identical" if worst == 0 else f"largest difference {worst:.3g}")
    return 0 if worst <= args.tol else 1


if __name__ == "__main__":
    sys.exit(main())

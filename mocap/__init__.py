"""mocap: real-time markerless motion capture on rpv_async (Part 2 of the paper).

Algorithms are pure functions on numpy arrays that know nothing of asyncio; only
``mocap.nodes`` registers them as RPV tasks. Subpackages:

- ``mocap.geometry``  cameras, calibration files, calibration from images, triangulation
- ``mocap.body``      14-part body model, analytic IK, filters, BVH/CSV/TRC export, drawing
- ``mocap.studio``    synthetic multi-camera studio with ground truth; real frame sources
- ``mocap.track2d``   background, skin colour model, deformable-ellipse blob tracking
- ``mocap.layout``    the six points and the arrays between the nodes (encoders, decoders)
- ``mocap.nodes``     the RPV tasks: capture, track2d, integrate, output
"""

from __future__ import annotations

__all__: list[str] = []

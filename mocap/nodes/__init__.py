"""The motion capture's RPV tasks: thin wrappers over the pure ``mocap`` functions.

Importing this package registers four keywords with ``rpv_async``'s task registry (and
exposes them as ``mocap.nodes:capture`` etc., the form a connection file can use without
anything importing this package first):

- ``mocap.capture`` -- a camera node: capture (synthetic studio or session video, paced by
  the FSS, YUV422) and, by default, its 2-D tracking (:mod:`mocap.nodes._camera`);
- ``mocap.track2d`` -- 2-D tracking of the frames another node captured;
- ``mocap.integrate`` -- the integration node: 3-D per point with viewpoint selection,
  filter, IK, occlusion prediction sent back to the cameras as async data, and the run
  folder (:mod:`mocap.nodes._integrate`);
- ``mocap.output`` -- the run folder's point files and report on a node of its own.

Array layouts between the nodes: :mod:`mocap.layout`. Example clusters:
``configs/mocap_2cam.yaml`` and ``configs/mocap_6cam.yaml`` (paper Fig. 15).
"""

from __future__ import annotations

from mocap.layout import (
    BLOB_COLUMNS,
    POSE_COLUMNS,
    decode_blobs,
    decode_views,
    encode_blobs,
    encode_pose,
    encode_views,
)
from mocap.nodes._args import CaptureArgs, IntegrateArgs, OutputArgs
from mocap.nodes._camera import capture_post, capture_pre, capture_user, track2d_user
from mocap.nodes._integrate import (
    integrate_post,
    integrate_pre,
    integrate_user,
    output_post,
    output_pre,
    output_user,
)
from rpv_async.node import TaskDef, register

__all__ = [
    "BLOB_COLUMNS",
    "KEYWORDS",
    "POSE_COLUMNS",
    "capture",
    "decode_blobs",
    "decode_views",
    "encode_blobs",
    "encode_pose",
    "encode_views",
    "integrate",
    "output",
    "track2d",
]

KEYWORDS: tuple[str, ...] = ("mocap.capture", "mocap.integrate", "mocap.output", "mocap.track2d")

# Module attributes too, so that a connection file can name a task as ``mocap.nodes:capture``
# (rpv_async imports the module on demand) without anything importing this package first.
capture = TaskDef(
    "mocap.capture", capture_user, capture_pre, capture_post,
    doc="capture one camera (studio, session or live source) and track its 2-D blobs",
    args_model=CaptureArgs,
)
track2d = TaskDef(
    "mocap.track2d", track2d_user, capture_pre, capture_post,
    doc="track the 2-D blobs of frames captured by another node",
    args_model=CaptureArgs,
)
integrate = TaskDef(
    "mocap.integrate", integrate_user, integrate_pre, integrate_post,
    doc="3-D points, viewpoint selection, filter, IK, occlusion prediction, run folder",
    args_model=IntegrateArgs,
)
output = TaskDef(
    "mocap.output", output_user, output_pre, output_post,
    doc="write the run folder's points and report from a pose input",
    args_model=OutputArgs,
)
for _definition in (capture, track2d, integrate, output):
    register(_definition)

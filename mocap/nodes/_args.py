"""The ``args:`` each motion-capture task accepts, as pydantic models.

The node checks a node's args against its task's model when it starts (before ``pre``, see
``rpv_async.node.check_args``): an unknown key or a wrong value is an error naming the PC
and the key, never silently ignored. The fields mirror what the tasks read; their meaning
is documented in :mod:`mocap.nodes._camera` and :mod:`mocap.nodes._integrate`. A task that
learns a new argument adds it here.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["CaptureArgs", "IntegrateArgs", "OutputArgs"]


class _InputArgs(BaseModel):
    """Where the run's cameras and frames come from (the block the configs share)."""

    model_config = ConfigDict(extra="forbid")

    session: str | None = Field(default=None, description="session folder to replay")
    calibration: str | None = Field(
        default=None, description="calibration file of live cameras (no session folder)")
    cameras: int = Field(default=6, ge=1, le=16, description="studio rig size")
    motion: str = Field(default="turn", description="studio motion")
    seed: int = Field(default=0, description="studio seed")
    frames: int | None = Field(default=None, ge=1, description="studio session length")
    skin: str | None = Field(default=None, description="skin model TOML")
    prerender: bool = Field(default=False, description="read every frame before the first FSS")
    subject_height: float | None = Field(
        default=None, gt=0, description="live cameras: the subject's height, metres")
    size: list[int] | str | None = Field(
        default=None, description="studio image size, [w, h] or 'WxH'")
    studio_fps: float | None = Field(
        default=None, gt=0, description="studio frame rate (default 30)")


class CaptureArgs(_InputArgs):
    """``mocap.capture`` / ``mocap.track2d``."""

    camera: int | None = Field(default=None, ge=1, description="this node's camera, 1-based")
    source: int | str | None = Field(
        default=None, description="live input: device index, URL, video, image folder/pattern")
    fps: float | None = Field(default=None, gt=0, description="frame rate of an image folder")
    warmup_frames: int = Field(
        default=60, ge=3, le=1000,
        description="live blob camera: frames read in pre (spread over a finite source, the "
                    "first of a stream) to estimate the background with the person excluded "
                    "and, without a skin model, self-train it")
    detector: Literal["blobs", "keypoints"] = Field(
        default="blobs", description="2-D stage (mocap.detectors)")
    track: bool = Field(default=True, description="also track and send blobs")
    stop_at: int | None = Field(default=None, ge=0, description="fault injection: go dark")
    fail_at: int | None = Field(default=None, ge=0, description="fault injection: crash")


class IntegrateArgs(_InputArgs):
    """``mocap.integrate``."""

    out: str | None = Field(default=None, description="run folder")
    mode: Literal["nview", "pair"] = Field(default="nview", description="fusion mode")
    foot_model: bool = Field(default=True, description="feet from the foot model")
    foot_model_shed: float | None = Field(
        default=0.25, ge=0.0,
        description="skip the foot model for a frame that starts more than this many frame "
                    "times after it was due (null: never)")
    detector: Literal["blobs", "keypoints"] = Field(
        default="blobs", description="the cameras' 2-D stage: its fusion options")
    mosaic: bool = Field(default=True, description="write mosaic.mp4")
    mosaic_every: int = Field(default=1, ge=1, description="every N-th frame in the mosaic")
    mosaic_mode: Literal["deferred", "thread"] = Field(default="deferred")
    figure: str = Field(default="lines", description="how the fitted figure is drawn")
    drop_share: float = Field(default=0.0, ge=0.0, lt=1.0,
                              description="fault injection: drop this share of frames here")
    drop_seed: int = Field(default=0, description="seed of drop_share's random drops")
    bvh_units: Literal["cm", "m"] = Field(default="cm", description="units of motion.bvh")
    stream: str | list[str] | None = Field(
        default=None,
        description="live pose out: osc://host:port or vmc://host:port (VMC), lsl://name "
                    "(mocap.stream)")


class OutputArgs(IntegrateArgs):
    """``mocap.output`` (the run folder on a node of its own)."""

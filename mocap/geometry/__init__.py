"""Cameras, calibration files, calibration from images, and triangulation (paper 3.3.4).

Pure numpy/OpenCV code that knows nothing of asyncio. World frame: metres, Z up;
extrinsics world→camera (``x_cam = R @ X + t``); OpenCV pixels; NaN = not observed.
"""

from __future__ import annotations

from mocap.geometry.calib_io import (
    dumps_qca,
    dumps_toml,
    load_calibration,
    loads_qca,
    loads_toml,
    save_calibration,
)
from mocap.geometry.calibrate import (
    Board,
    CalibrationResult,
    CameraReport,
    calibrate_cameras,
    detect_board,
    render_board_view,
)
from mocap.geometry.camera import Camera, CameraGroup, distort_normalized, undistort_normalized
from mocap.geometry.triangulation import (
    RayPair,
    Triangulation,
    nearest_point_on_ray,
    ray_distance,
    triangulate_dlt,
    triangulate_pair,
    triangulate_views,
)

__all__ = [
    "Board",
    "CalibrationResult",
    "Camera",
    "CameraGroup",
    "CameraReport",
    "RayPair",
    "Triangulation",
    "calibrate_cameras",
    "detect_board",
    "distort_normalized",
    "dumps_qca",
    "dumps_toml",
    "load_calibration",
    "loads_qca",
    "loads_toml",
    "nearest_point_on_ray",
    "ray_distance",
    "render_board_view",
    "save_calibration",
    "triangulate_dlt",
    "triangulate_pair",
    "triangulate_views",
    "undistort_normalized",
]

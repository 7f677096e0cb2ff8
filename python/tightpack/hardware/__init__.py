"""The real cell's Python side: SR300 cameras (pyrealsense2, the
``hardware`` extra) and the camera-to-robot calibration."""

from tightpack.hardware.calibration import (
    CameraCalibration,
    CellCalibration,
    Intrinsics,
    calibrate_camera,
    deproject,
    rigid_transform,
    tool_point_from_depth,
)
from tightpack.hardware.sr300 import (
    SR300_DEPTH_UNIT_M,
    DepthFrame,
    RealSenseSource,
    SR300Camera,
    SR300Cameras,
    StaticFrameSource,
    write_software_recording,
)

__all__ = [
    "CameraCalibration",
    "CellCalibration",
    "Intrinsics",
    "calibrate_camera",
    "deproject",
    "rigid_transform",
    "tool_point_from_depth",
    "SR300_DEPTH_UNIT_M",
    "DepthFrame",
    "RealSenseSource",
    "SR300Camera",
    "SR300Cameras",
    "StaticFrameSource",
    "write_software_recording",
]

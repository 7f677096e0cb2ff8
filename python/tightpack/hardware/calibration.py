"""Camera-to-robot calibration from tool positions seen in depth.

The arm moves the tool tip (with a small calibration sphere or disc on the
cup, the surface nearest to the camera in a region of interest) to ``N``
known positions in the robot base frame (from forward kinematics); the
camera sees each as a 3-D point in its own frame (:func:`tool_point_from_depth`).
The rigid transform ``robot_from_camera`` minimizing the squared distances
(Kabsch / Umeyama without scale, via SVD) is the camera's extrinsic
calibration. Cameras use the OpenCV frame (x right, y down, z forward); all
lengths are metres.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tightpack.errors import ConfigError

__all__ = [
    "Intrinsics",
    "CameraCalibration",
    "CellCalibration",
    "rigid_transform",
    "calibrate_camera",
    "tool_point_from_depth",
    "deproject",
]


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a depth image (pixels), no distortion."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def validate(self, where: str = "intrinsics") -> None:
        """Raise :class:`ConfigError` naming the field when out of range."""
        for name in ("width", "height"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 1 <= v <= 10_000):
                raise ConfigError(f"{where}.{name} = {v!r}, allowed 1..=10000")
        for name in ("fx", "fy"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"{where}.{name} = {v!r}, allowed (0, inf)")
        for name in ("cx", "cy"):
            if not np.isfinite(getattr(self, name)):
                raise ConfigError(f"{where}.{name} is not finite")

    def as_dict(self) -> dict[str, float]:
        """The dict the Rust cell expects (``width`` ... ``cy``)."""
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}


def _as_pose(m: ArrayLike, where: str) -> NDArray[np.float64]:
    a = np.asarray(m, dtype=np.float64)
    if a.shape != (4, 4) or not np.all(np.isfinite(a)):
        raise ConfigError(f"{where}: expected a finite 4x4 matrix, got shape {a.shape}")
    r = a[:3, :3]
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) < 0 or np.abs(a[3] - [0, 0, 0, 1]).max() > 1e-12:
        raise ConfigError(f"{where}: not a rigid transform (rotation orthonormal to 1e-6, last row 0 0 0 1)")
    return a


@dataclass
class CameraCalibration:
    """One camera: intrinsics, ``world_from_camera`` and the fit residual."""

    intrinsics: Intrinsics
    world_from_camera: NDArray[np.float64]
    rms_error_m: float | None = None
    serial: str | None = None

    def __post_init__(self) -> None:
        self.intrinsics.validate()
        self.world_from_camera = _as_pose(self.world_from_camera, "world_from_camera")

    def to_json(self) -> dict[str, Any]:
        return {
            "intrinsics": self.intrinsics.as_dict(),
            "world_from_camera": self.world_from_camera.tolist(),
            "rms_error_m": self.rms_error_m,
            "serial": self.serial,
        }

    @staticmethod
    def from_json(d: Mapping[str, Any], where: str = "camera") -> "CameraCalibration":
        try:
            k = d["intrinsics"]
            intr = Intrinsics(int(k["width"]), int(k["height"]), float(k["fx"]), float(k["fy"]), float(k["cx"]), float(k["cy"]))
            m = d["world_from_camera"]
        except (KeyError, TypeError, ValueError) as e:
            raise ConfigError(f"{where}: missing or malformed field {e}") from e
        intr.validate(f"{where}.intrinsics")
        return CameraCalibration(intr, _as_pose(m, f"{where}.world_from_camera"), d.get("rms_error_m"), d.get("serial"))


@dataclass
class CellCalibration:
    """The calibration file of the cell: one entry per camera (``init``, ``goal``)."""

    cameras: dict[str, CameraCalibration] = field(default_factory=dict)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps({"cameras": {k: v.to_json() for k, v in self.cameras.items()}}, indent=2))

    @staticmethod
    def load(path: str | Path) -> "CellCalibration":
        try:
            d = json.loads(Path(path).read_text())
        except json.JSONDecodeError as e:
            raise ConfigError(f"{path}: not JSON: {e}") from e
        cams = d.get("cameras") if isinstance(d, dict) else None
        if not isinstance(cams, dict) or not cams:
            raise ConfigError(f"{path}: expected {{'cameras': {{'init': ..., 'goal': ...}}}}")
        out = {}
        for name, c in cams.items():
            if name not in ("init", "goal"):
                raise ConfigError(f"{path}: camera `{name}`, allowed init, goal")
            out[name] = CameraCalibration.from_json(c, f"cameras.{name}")
        return CellCalibration(out)


def rigid_transform(src: ArrayLike, dst: ArrayLike) -> tuple[NDArray[np.float64], float]:
    """Least-squares rigid transform ``T`` with ``dst ~ T @ src`` (points as rows).

    Returns the 4x4 matrix and the RMS residual (m). Needs at least 3 finite,
    non-collinear point pairs.
    """
    a = np.asarray(src, dtype=np.float64)
    b = np.asarray(dst, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise ConfigError(f"point sets must both be N x 3, got {a.shape} and {b.shape}")
    if a.shape[0] < 3:
        raise ConfigError(f"need at least 3 point pairs, got {a.shape[0]}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ConfigError("point sets must be finite")
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    a0, b0 = a - ca, b - cb
    sv = np.linalg.svd(a0, compute_uv=False)
    if sv[1] < 1e-6 * max(sv[0], 1e-12):
        raise ConfigError("the points are (nearly) collinear: the rotation is not determined")
    u, _, vt = np.linalg.svd(a0.T @ b0)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = cb - r @ ca
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    res = b - (a @ r.T + t)
    return m, float(np.sqrt((res**2).sum(axis=1).mean()))


def calibrate_camera(
    tool_in_robot_m: ArrayLike, tool_in_camera_m: ArrayLike, intrinsics: Intrinsics, world_from_robot: ArrayLike | None = None
) -> CameraCalibration:
    """``world_from_camera`` from tool tip positions in the robot base frame
    (FK) and the same positions seen by the camera (camera frame)."""
    robot_from_camera, rms = rigid_transform(tool_in_camera_m, tool_in_robot_m)
    wr = np.eye(4) if world_from_robot is None else _as_pose(world_from_robot, "world_from_robot")
    return CameraCalibration(intrinsics, wr @ robot_from_camera, rms)


def deproject(depth_m: NDArray[np.floating[Any]], k: Intrinsics) -> NDArray[np.float64]:
    """Camera-frame points (H x W x 3) of a depth image (pixel centres at
    integer coordinates, as the simulated camera)."""
    h, w = depth_m.shape
    v, u = np.mgrid[0:h, 0:w]
    z = depth_m.astype(np.float64)
    return np.stack([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z], axis=-1)


def tool_point_from_depth(
    depth_m: NDArray[np.floating[Any]],
    k: Intrinsics,
    roi: tuple[int, int, int, int] | None = None,
    band_m: float = 0.004,
    marker_radius_m: float = 0.0,
) -> NDArray[np.float64]:
    """The calibration marker on the tool tip in the camera frame: the
    centroid of the valid pixels within ``band_m`` of the nearest depth inside
    ``roi = (u0, v0, u1, v1)`` (the marker is the surface nearest to the
    camera there). For a sphere of ``marker_radius_m`` the selected pixels
    are the cap of height ``band_m`` around its point of least depth, whose
    surface centroid lies ``band_m / 2`` behind that point along the optical
    axis, so the centre is ``marker_radius_m - band_m / 2`` further along z."""
    if depth_m.ndim != 2 or depth_m.shape != (k.height, k.width):
        raise ConfigError(f"depth image {depth_m.shape} does not match the intrinsics {k.height}x{k.width}")
    if not (np.isfinite(band_m) and band_m > 0):
        raise ConfigError(f"band_m = {band_m}, allowed (0, inf)")
    u0, v0, u1, v1 = roi if roi is not None else (0, 0, k.width, k.height)
    if not (0 <= u0 < u1 <= k.width and 0 <= v0 < v1 <= k.height):
        raise ConfigError(f"roi {roi} outside the {k.width}x{k.height} image")
    d = np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, np.inf).astype(np.float64)
    win = np.full_like(d, np.inf)
    win[v0:v1, u0:u1] = d[v0:v1, u0:u1]
    near = win.min()
    if not np.isfinite(near):
        raise ConfigError("no valid depth inside the region of interest")
    sel = win <= near + band_m
    pts = deproject(np.where(sel, d, 0.0), k)[sel]
    c = pts.mean(axis=0)
    if marker_radius_m:
        c = c + np.array([0.0, 0.0, marker_radius_m - 0.5 * band_m])
    return c

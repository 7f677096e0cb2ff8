"""SR300 camera code and the camera-to-robot calibration.

* The least-squares rigid transform recovers a golden transform exactly
  from noise-free points and to the noise level from noisy ones.
* The full calibration routine (sphere marker on the tool rendered into
  synthetic depth images at 8 tool positions) recovers the golden
  ``world_from_camera`` within 1 mm and 0.1 degrees.
* Depth frames of a pyrealsense2 software-device recording play back
  bit-exactly through :class:`RealSenseSource` into the cell's observation
  (skipped when pyrealsense2 is not installed).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tightpack.errors import ConfigError
from tightpack.hardware import (
    SR300_DEPTH_UNIT_M,
    CameraCalibration,
    CellCalibration,
    DepthFrame,
    Intrinsics,
    SR300Camera,
    SR300Cameras,
    StaticFrameSource,
    calibrate_camera,
    rigid_transform,
    tool_point_from_depth,
)

K = Intrinsics(640, 480, 615.96, 615.96, 319.5, 239.5)


def rot(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    x = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * x + (1 - math.cos(angle)) * x @ x


def golden_world_from_camera() -> np.ndarray:
    """A camera 0.65 m above the goal bin looking down (optical axis -z),
    slightly tilted."""
    t = np.eye(4)
    t[:3, :3] = rot([0.1, 0.2, 1.0], 0.3) @ rot([1, 0, 0], math.pi)
    t[:3, 3] = [0.55, -0.2, 0.65]
    return t


def test_rigid_transform_recovers_the_golden_transform() -> None:
    rng = np.random.default_rng(0)
    g = golden_world_from_camera()
    src = rng.uniform(-0.2, 0.2, (12, 3)) + [0, 0, 0.5]
    dst = src @ g[:3, :3].T + g[:3, 3]
    m, rms = rigid_transform(src, dst)
    assert np.abs(m - g).max() < 1e-12
    assert rms < 1e-12
    noisy = dst + rng.normal(0, 0.001, dst.shape)
    m, rms = rigid_transform(src, noisy)
    assert np.abs(m[:3, 3] - g[:3, 3]).max() < 0.002
    # 1 mm per axis: sqrt(3) mm per point, less the 6 fitted dof: about 1.6 mm
    assert 0.0012 < rms < 0.002


def test_rigid_transform_refuses_degenerate_input() -> None:
    with pytest.raises(ConfigError, match="at least 3"):
        rigid_transform(np.zeros((2, 3)), np.zeros((2, 3)))
    line = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], dtype=float)
    with pytest.raises(ConfigError, match="collinear"):
        rigid_transform(line, line)
    with pytest.raises(ConfigError, match="finite"):
        rigid_transform(np.full((3, 3), np.nan), np.zeros((3, 3)))


def render_sphere(center_cam: np.ndarray, radius: float, k: Intrinsics = K, floor_m: float = 0.65) -> np.ndarray:
    """Exact depth (along z) of a sphere in front of a flat background."""
    v, u = np.mgrid[0 : k.height, 0 : k.width]
    d = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u, dtype=float)], axis=-1)
    # ray p = s * d (z = s): |s d - c|^2 = r^2
    a = (d * d).sum(-1)
    b = -2 * (d * center_cam).sum(-1)
    c = center_cam @ center_cam - radius**2
    disc = b * b - 4 * a * c
    s = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.inf)
    return np.minimum(s, floor_m).astype(np.float32)


def test_calibration_from_tool_positions_seen_in_depth() -> None:
    g = golden_world_from_camera()
    camera_from_world = np.linalg.inv(g)
    r = 0.015  # marker sphere on the cup
    tool_world = np.array(
        [[x, y, z] for x in (0.45, 0.6) for y in (-0.28, -0.12) for z in (0.12, 0.25)], dtype=float
    )
    seen = []
    for p in tool_world:
        c = camera_from_world[:3, :3] @ p + camera_from_world[:3, 3]
        depth = render_sphere(c, r)
        seen.append(tool_point_from_depth(depth, K, band_m=0.002, marker_radius_m=r))
        # each marker centre within 1 mm
        assert np.linalg.norm(seen[-1] - c) < 0.001
    cal = calibrate_camera(tool_world, np.array(seen), K)
    assert np.abs(cal.world_from_camera[:3, 3] - g[:3, 3]).max() < 0.001
    dr = cal.world_from_camera[:3, :3].T @ g[:3, :3]
    angle = math.degrees(math.acos(np.clip((np.trace(dr) - 1) / 2, -1, 1)))
    assert angle < 0.1
    assert cal.rms_error_m is not None and cal.rms_error_m < 0.001


def test_calibration_file_round_trip_and_validation(tmp_path) -> None:
    cal = CellCalibration({"goal": CameraCalibration(K, golden_world_from_camera(), 0.0004, "123")})
    p = tmp_path / "cal.json"
    cal.save(p)
    back = CellCalibration.load(p)
    assert back.cameras["goal"].intrinsics == K
    assert np.array_equal(back.cameras["goal"].world_from_camera, golden_world_from_camera())
    p.write_text('{"cameras": {"side": {}}}')
    with pytest.raises(ConfigError, match="allowed init, goal"):
        CellCalibration.load(p)
    bad = golden_world_from_camera()
    bad[:3, :3] *= 2
    with pytest.raises(ConfigError, match="rigid"):
        CameraCalibration(K, bad)
    with pytest.raises(ConfigError, match=r"intrinsics.fx"):
        CameraCalibration(Intrinsics(640, 480, -1.0, 600.0, 320.0, 240.0), np.eye(4))


def test_camera_observation_from_a_fake_frame_source() -> None:
    counts = np.zeros((K.height, K.width), dtype=np.uint16)
    counts[100:200, 300:400] = 4000  # 0.5 m
    cam = SR300Camera(StaticFrameSource([DepthFrame(counts, SR300_DEPTH_UNIT_M, K)]), CameraCalibration(K, golden_world_from_camera()))
    cams = SR300Cameras(cam, cam)
    obs = cams.capture("goal", 1.5)
    d = obs["depth_m"]
    assert d.dtype == np.float32 and d.shape == (480, 640)
    assert d[150, 350] == np.float32(0.5) and d[0, 0] == 0.0
    assert not np.isnan(d).any()
    assert obs["intrinsics"]["fx"] == K.fx
    assert np.allclose(obs["world_from_camera"], golden_world_from_camera())
    with pytest.raises(ConfigError, match="allowed init, goal"):
        cams.capture("side")


def test_software_device_recording_plays_back_into_the_observation(tmp_path) -> None:
    try:
        import pyrealsense2 as rs  # noqa: F401
    except ImportError as e:  # the wheel also needs the system's libusb-1.0
        pytest.skip(f"pyrealsense2 (the hardware extra) is not usable here: {e}")
    from tightpack.hardware import RealSenseSource, write_software_recording

    k = Intrinsics(64, 48, 61.596, 61.596, 31.5, 23.5)
    rng = np.random.default_rng(1)
    frames = [rng.integers(1600, 9000, (48, 64)).astype(np.uint16) for _ in range(3)]
    frames[1][5:10, 5:10] = 0  # no return
    path = tmp_path / "sr300.bag"
    write_software_recording(path, frames, k)
    assert path.stat().st_size > 0
    src = RealSenseSource(playback=path)
    try:
        # librealsense stores the intrinsics as float32
        got_k = src.intrinsics
        assert (got_k.width, got_k.height) == (k.width, k.height)
        for a in ("fx", "fy", "cx", "cy"):
            assert math.isclose(getattr(got_k, a), getattr(k, a), rel_tol=1e-6)
        cam = SR300Camera(src, CameraCalibration(got_k, golden_world_from_camera()))
        got = [src.read() for _ in range(3)]
        assert abs(got[0].depth_unit_m - SR300_DEPTH_UNIT_M) < 1e-9
        for f, g in zip(frames, got):
            assert np.array_equal(f, g.counts)
        obs = SR300Camera(StaticFrameSource([got[1]]), cam.calibration).capture(0.0)
    finally:
        src.close()
    assert obs["depth_m"][7, 7] == 0.0
    assert np.array_equal(obs["depth_m"], got[1].counts.astype(np.float32) * np.float32(SR300_DEPTH_UNIT_M))
    # the end of the recording is an error, not a hang
    from tightpack.errors import NotFoundError

    src2 = RealSenseSource(playback=path, timeout_ms=300)
    try:
        for _ in range(3):
            src2.read()
        with pytest.raises(NotFoundError):
            src2.read()
    finally:
        src2.close()


def test_python_camera_through_the_cells_bridge() -> None:
    """What the Rust cell receives from a Python camera: the depth
    deprojected with the calibration into world points (pixel centres at
    integer coordinates), bad depths dropped."""
    from tightpack import _core

    counts = np.zeros((K.height, K.width), dtype=np.uint16)
    counts[240, 320] = 4000  # 0.5 m
    counts[10, 20] = 8000  # 1.0 m
    g = golden_world_from_camera()
    cam = SR300Camera(StaticFrameSource([DepthFrame(counts, SR300_DEPTH_UNIT_M, K)]), CameraCalibration(K, g))
    pts = np.array(_core._capture_through_bridge(SR300Cameras(cam, cam), "init")).reshape(-1, 3)
    assert pts.shape == (2, 3)
    for (v, u, z), p in zip([(10, 20, 1.0), (240, 320, 0.5)], pts):
        pc = np.array([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z])
        assert np.allclose(p, g[:3, :3] @ pc + g[:3, 3], atol=1e-6)

    class Broken:
        def capture(self, camera: str, stamp_s: float) -> dict:
            return {"depth_m": np.zeros((2, 2), np.float32), "intrinsics": K.as_dict(), "world_from_camera": np.eye(4).tolist()}

    from tightpack.errors import TightpackIOError

    with pytest.raises(TightpackIOError, match="intrinsics 640x480 for a 2x2 frame"):
        _core._capture_through_bridge(Broken(), "goal")

"""Intel RealSense SR300 depth cameras for the real cell (pyrealsense2 2.54.x,
the ``hardware`` extra: the last release that still supports the SR300).

A camera is a frame source (a live device, a ``.bag`` recording played back,
or any object with :meth:`FrameSource.read`) plus its calibration
(:mod:`tightpack.hardware.calibration`). :class:`SR300Cameras` is what
``tightpack deploy`` hands to the Rust cell as its depth source: its
``capture(camera, stamp_s)`` returns the depth in metres (float32, 0 = no
return, never NaN), the intrinsics and ``world_from_camera``, the same
observation the simulated camera feeds the pipeline.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, Sequence

import numpy as np
from numpy.typing import NDArray

from tightpack.errors import ConfigError, NotFoundError
from tightpack.hardware.calibration import CameraCalibration, CellCalibration, Intrinsics

__all__ = [
    "DepthFrame",
    "FrameSource",
    "StaticFrameSource",
    "RealSenseSource",
    "SR300Camera",
    "SR300Cameras",
    "write_software_recording",
    "SR300_DEPTH_UNIT_M",
]

#: The SR300's depth unit (m per count), DESIGN.md.
SR300_DEPTH_UNIT_M = 0.000125


@dataclass
class DepthFrame:
    """One raw depth frame: 16-bit counts, the depth unit and intrinsics."""

    counts: NDArray[np.uint16]
    depth_unit_m: float
    intrinsics: Intrinsics
    timestamp_ms: float = 0.0

    def depth_m(self) -> NDArray[np.float32]:
        """Depth in metres; 0 where the camera gave no return."""
        if self.counts.shape != (self.intrinsics.height, self.intrinsics.width):
            raise ConfigError(f"frame {self.counts.shape} does not match the intrinsics {self.intrinsics.height}x{self.intrinsics.width}")
        if not (np.isfinite(self.depth_unit_m) and self.depth_unit_m > 0):
            raise ConfigError(f"depth_unit_m = {self.depth_unit_m}, allowed (0, inf)")
        return (self.counts.astype(np.float32) * np.float32(self.depth_unit_m)).astype(np.float32)


class FrameSource(Protocol):
    """Anything that yields depth frames."""

    def read(self) -> DepthFrame: ...


class StaticFrameSource:
    """Frames from memory, in order, repeating the last (tests, replays)."""

    def __init__(self, frames: Sequence[DepthFrame]):
        if not frames:
            raise ConfigError("StaticFrameSource needs at least one frame")
        self._frames = list(frames)
        self._i = 0

    def read(self) -> DepthFrame:
        f = self._frames[min(self._i, len(self._frames) - 1)]
        self._i += 1
        return f


def _rs() -> Any:
    try:
        import pyrealsense2 as rs  # type: ignore[import-not-found]
    except ImportError as e:  # pragma: no cover - depends on the extra
        raise NotFoundError("pyrealsense2 is not installed: pip install 'tightpack[hardware]'") from e
    return rs


class RealSenseSource:
    """Depth frames from an SR300 (``serial``; any device when ``None``) or a
    ``.bag`` recording (``playback``, read frame by frame, not in real time),
    through pyrealsense2. The depth unit is the depth sensor's
    ``depth_units`` option (the recording's on playback)."""

    def __init__(
        self,
        serial: str | None = None,
        playback: str | Path | None = None,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        timeout_ms: int = 5000,
    ):
        rs = _rs()
        self._rs = rs
        self._timeout_ms = int(timeout_ms)
        self._pipe = None
        self._sensor = None
        if playback is not None:
            if not Path(playback).is_file():
                raise NotFoundError(f"recording {playback} not found")
            dev = rs.context().load_device(str(playback))
            dev.as_playback().set_real_time(False)
            sensor = next((x for x in dev.query_sensors() if x.is_depth_sensor()), dev.query_sensors()[0])
            profile = next(p for p in sensor.get_stream_profiles() if p.stream_type() == rs.stream.depth)
            self._queue = rs.frame_queue(64, keep_frames=True)
            sensor.open(profile)
            sensor.start(self._queue)
            self._sensor = sensor
            vs = profile.as_video_stream_profile()
            self._unit = float(sensor.get_option(rs.option.depth_units))
        else:
            self._pipe = rs.pipeline()
            cfg = rs.config()
            if serial:
                cfg.enable_device(serial)
            cfg.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
            prof = self._pipe.start(cfg)
            self._unit = float(prof.get_device().first_depth_sensor().get_depth_scale())
            vs = prof.get_stream(rs.stream.depth).as_video_stream_profile()
        i = vs.get_intrinsics()
        self.intrinsics = Intrinsics(int(i.width), int(i.height), float(i.fx), float(i.fy), float(i.ppx), float(i.ppy))

    def read(self) -> DepthFrame:
        """The next depth frame (waits up to ``timeout_ms``)."""
        try:
            if self._pipe is not None:
                f = self._pipe.wait_for_frames(self._timeout_ms).get_depth_frame()
            else:
                f = self._queue.wait_for_frame(self._timeout_ms)
        except RuntimeError as e:
            raise NotFoundError(f"no depth frame: {e}") from e
        counts = np.asanyarray(f.get_data()).astype(np.uint16, copy=True)
        return DepthFrame(counts, self._unit, self.intrinsics, float(f.get_timestamp()))

    def close(self) -> None:
        if self._pipe is not None:
            self._pipe.stop()
        if self._sensor is not None:
            self._sensor.stop()
            self._sensor.close()


class SR300Camera:
    """A frame source with its calibration; :meth:`capture` gives the cell's
    observation dict."""

    def __init__(self, source: FrameSource, calibration: CameraCalibration):
        self.source = source
        self.calibration = calibration

    def capture(self, stamp_s: float = 0.0) -> dict[str, Any]:
        f = self.source.read()
        k = self.calibration.intrinsics
        if (f.intrinsics.width, f.intrinsics.height) != (k.width, k.height):
            raise ConfigError(f"frame {f.intrinsics.width}x{f.intrinsics.height} but calibrated for {k.width}x{k.height}")
        depth = f.depth_m()
        depth[~np.isfinite(depth) | (depth < 0)] = 0.0
        return {
            "depth_m": np.ascontiguousarray(depth, dtype=np.float32),
            "intrinsics": k.as_dict(),
            "world_from_camera": self.calibration.world_from_camera.tolist(),
            "stamp_s": float(stamp_s),
        }


class SR300Cameras:
    """The cell's two cameras (``init`` above B_init, ``goal`` above B_goal):
    the depth source ``tightpack._core.deploy_policy`` accepts."""

    def __init__(self, init: SR300Camera, goal: SR300Camera):
        self.cameras = {"init": init, "goal": goal}

    @staticmethod
    def open(calibration: str | Path, serials: dict[str, str] | None = None) -> "SR300Cameras":
        """Open both devices of a calibration file (serials from the file or
        ``serials``)."""
        cal = CellCalibration.load(calibration)
        cams = {}
        for name in ("init", "goal"):
            if name not in cal.cameras:
                raise ConfigError(f"{calibration}: no calibration for camera `{name}`")
            c = cal.cameras[name]
            serial = (serials or {}).get(name) or c.serial
            cams[name] = SR300Camera(RealSenseSource(serial=serial, width=c.intrinsics.width, height=c.intrinsics.height), c)
        return SR300Cameras(cams["init"], cams["goal"])

    def capture(self, camera: str, stamp_s: float = 0.0) -> dict[str, Any]:
        if camera not in self.cameras:
            raise ConfigError(f"camera `{camera}`, allowed init, goal")
        return self.cameras[camera].capture(stamp_s)


def write_software_recording(path: str | Path, frames: Sequence[NDArray[np.uint16]], k: Intrinsics, depth_unit_m: float = SR300_DEPTH_UNIT_M, fps: int = 30) -> None:
    """Write depth frames (16-bit counts) as a ``.bag`` recording of a
    pyrealsense2 software device with the SR300's depth stream layout."""
    rs = _rs()
    sd = rs.software_device()
    sensor = sd.add_sensor("Depth")
    intr = rs.intrinsics()
    intr.width, intr.height = k.width, k.height
    intr.fx, intr.fy, intr.ppx, intr.ppy = k.fx, k.fy, k.cx, k.cy
    intr.model = rs.distortion.none
    intr.coeffs = [0.0] * 5
    vs = rs.video_stream()
    vs.type = rs.stream.depth
    vs.index = 0
    vs.uid = 0
    vs.width, vs.height, vs.fps, vs.bpp = k.width, k.height, fps, 2
    vs.fmt = rs.format.z16
    vs.intrinsics = intr
    profile = sensor.add_video_stream(vs)
    sensor.add_read_only_option(rs.option.depth_units, float(depth_unit_m))
    recorder = rs.recorder(str(path), sd)
    sensor.open(profile)
    sensor.start(lambda f: None)
    for i, img in enumerate(frames):
        a = np.ascontiguousarray(img, dtype=np.uint16)
        if a.shape != (k.height, k.width):
            raise ConfigError(f"frame {i}: shape {a.shape}, expected {(k.height, k.width)}")
        f = rs.software_video_frame()
        f.pixels = a.tobytes()
        f.stride = k.width * 2
        f.bpp = 2
        f.timestamp = i * 1000.0 / fps
        f.domain = rs.timestamp_domain.hardware_clock
        f.frame_number = i
        f.profile = profile.as_video_stream_profile()
        sensor.on_video_frame(f)
    sensor.stop()
    sensor.close()
    del recorder

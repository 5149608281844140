"""The wrist camera on hardware: an Intel RealSense D435i through ``pyrealsense2`` (design 2.3).

Depth (z16) and colour (rgb8) streams at the same resolution (the protocol's, default 640x480 at 30 fps), the
depth aligned to the colour image with ``rs.align(rs.stream.color)``, so one pinhole model (the colour stream's
intrinsics, read from the device) describes both. Depth units are converted to metres with the device's depth
scale (0.001 m per unit on a D435i by default); 0 stays "invalid". Optional librealsense post-processing:
spatial filtering and hole filling of the aligned depth, off by default.

Distortion: a D435i reports its colour stream with the inverse Brown-Conrady model and, on recent firmware,
non-zero coefficients; the aligned depth shares that geometry. Perception deprojects with a pinhole model, so
both images are resampled onto the undistorted pinhole grid of the same fx, fy, cx, cy (maps computed once at
``open``; nothing is done when the coefficients are zero).

A camera that stops sending frames (unplugged, a USB reset) raises ``WorldInterrupted``: during an attempt that
is an interruption, not the participant's failure.

``pyrealsense2`` is imported only when a camera opens. The camera pose in the base frame is not known here: the
Kinova world composes it from the arm's pose and the hand-eye transform.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from study.errors import UserError
from study.worlds.base import WorldInterrupted
from study.worlds.hardware_common import Clock, import_optional
from vosa.camera import CameraIntrinsics

INSTALL_HINT = "install it with `pip install pyrealsense2` (or `pip install -e '.[hardware]'`); see docs/hardware.md"


def import_pyrealsense2() -> ModuleType:
    """The ``pyrealsense2`` module, or a one-line ``UserError`` with the install hint."""
    return import_optional("pyrealsense2", INSTALL_HINT)


RESUME = "then run the same `vosa-study run` command again to resume"


def undistortion_maps(width: int, height: int, fx: float, fy: float, cx: float, cy: float, model: str,
                      coeffs: list[float]) -> tuple[np.ndarray, np.ndarray] | None:
    """For each pixel of the undistorted pinhole image (same fx, fy, cx, cy), the (x, y) pixel of the distorted
    image it comes from, as float32 maps for ``cv2.remap``; None when there is no distortion.

    model: librealsense's name, "inverse_brown_conrady" (what a D435i's colour stream reports: its coefficients
    take a distorted pixel to an undistorted ray, as in ``rs2_deproject_pixel_to_point``, so the map is that
    function's inverse, found by fixed-point iteration) or "modified_brown_conrady" / "brown_conrady" (the
    coefficients take a ray to its distorted pixel, as in ``rs2_project_point_to_pixel``).
    """
    k1, k2, p1, p2, k3 = (float(c) for c in (list(coeffs) + [0.0] * 5)[:5])
    if model == "none" or not any((k1, k2, p1, p2, k3)):
        return None
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    xu, yu = (u - cx) / fx, (v - cy) / fy

    def brown(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r2 = x * x + y * y
        f = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
        return (x * f + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                y * f + 2.0 * p2 * x * y + p1 * (r2 + 2.0 * y * y))

    if model == "inverse_brown_conrady":
        xd, yd = xu.copy(), yu.copy()
        for _ in range(20):  # the distortion is a small perturbation of the identity: this converges fast
            fx_d, fy_d = brown(xd, yd)
            xd, yd = xd + (xu - fx_d), yd + (yu - fy_d)
    elif model in ("modified_brown_conrady", "brown_conrady"):
        xd, yd = brown(xu, yu)
    else:
        raise UserError(f"the RealSense colour stream reports the {model} distortion model, which this program "
                        f"does not undo; expected inverse_brown_conrady (a D435i)")
    return (xd * fx + cx).astype(np.float32), (yd * fy + cy).astype(np.float32)


# Image sizes a D435i streams for both depth and colour (its firmware's mode tables).
D435I_SHARED_MODES = ((424, 240), (640, 360), (640, 480), (848, 480), (1280, 720))


def stream_mode_for(width: int, height: int) -> tuple[int, int]:
    """The D435i mode to stream for an output of ``width`` x ``height``: itself when the camera has it, else the
    smallest mode of the same aspect ratio at least as large (downscaled afterwards), else 640x480."""
    if (width, height) in D435I_SHARED_MODES:
        return (width, height)
    same_aspect = [m for m in D435I_SHARED_MODES
                   if abs(m[0] / m[1] - width / height) < 0.01 and m[0] >= width and m[1] >= height]
    return min(same_aspect) if same_aspect else (640, 480)


@dataclass(frozen=True)
class RealSenseConfig:
    """Which camera and streams to open.

    width, height: pixels of the frames handed out (the protocol's resolution). The streams run at
    ``stream_mode_for(width, height)``; when that differs (a D435i has no 320x240 depth mode) the aligned frames
    are downscaled, colour by area averaging, depth by nearest neighbour (no depths invented across edges), and
    the intrinsics scaled with them. fps: frames per second (6, 15, 30, 60). serial: a device's serial number,
    or None for the first one found. spatial_filter / hole_filling: librealsense post-processing of the depth (off by
    default; the paper used neither). frame_timeout_ms: how long ``latest`` waits when no frame is queued.
    """

    width: int = 640
    height: int = 480
    fps: int = 30
    serial: str | None = None
    spatial_filter: bool = False
    hole_filling: bool = False
    frame_timeout_ms: int = 5000


@dataclass(frozen=True, eq=False)
class CameraCapture:
    """One aligned frame.

    rgb: (H, W, 3) uint8. depth: (H, W) float32 metres along the optical axis, 0 invalid, aligned to ``rgb``.
    intrinsics: the colour stream's pinhole model (OpenCV axes). device_time_s: the frameset's timestamp in
    seconds (``frames.get_timestamp()`` / 1000, librealsense's clock). host_time_s: when it was received, on the
    caller's clock. capture_time_s: the device timestamp mapped onto the caller's clock (the smallest observed
    receive delay taken as the offset), the best estimate of when the image was exposed. frame_number: the
    device's frame counter.
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    device_time_s: float
    host_time_s: float
    capture_time_s: float
    frame_number: int


class RealSenseCamera:
    """A D435i streaming aligned RGB-D frames. Use ``open()`` / ``close()`` or ``with camera: ...``."""

    def __init__(self, config: RealSenseConfig | None = None, *, clock: Clock = time.monotonic) -> None:
        self.config = config or RealSenseConfig()
        self._clock = clock
        self._pipeline: Any = None
        self._align: Any = None
        self._filters: list[Any] = []
        self._offset_s: float | None = None
        self._undistort: tuple[np.ndarray, np.ndarray] | None = None
        self.distortion = "none"
        self.intrinsics: CameraIntrinsics | None = None
        self.stream_intrinsics: CameraIntrinsics | None = None
        self.depth_scale_m: float = 0.0
        self.info: dict[str, str] = {}

    def open(self) -> None:
        """Start the streams; raise ``UserError`` (one line) when no camera or no matching mode is found."""
        if self._pipeline is not None:
            return
        rs = import_pyrealsense2()
        cfg = self.config
        devices = list(rs.context().query_devices())
        if not devices:
            raise UserError("no RealSense camera found: check the USB 3 cable (see docs/hardware.md)")
        if cfg.serial is not None and all(d.get_info(rs.camera_info.serial_number) != cfg.serial for d in devices):
            found = ", ".join(d.get_info(rs.camera_info.serial_number) for d in devices)
            raise UserError(f"no RealSense camera with serial {cfg.serial} (found: {found})")
        rs_config = rs.config()
        if cfg.serial is not None:
            rs_config.enable_device(cfg.serial)
        sw, sh = stream_mode_for(cfg.width, cfg.height)
        rs_config.enable_stream(rs.stream.depth, sw, sh, rs.format.z16, cfg.fps)
        rs_config.enable_stream(rs.stream.color, sw, sh, rs.format.rgb8, cfg.fps)
        pipeline = rs.pipeline()
        try:
            profile = pipeline.start(rs_config)
        except RuntimeError as exc:
            raise UserError(
                f"the RealSense camera cannot stream depth and colour at {sw}x{sh} {cfg.fps} fps "
                f"({' '.join(str(exc).split())}); choose a D435i mode such as 640x480 at 30 fps"
            ) from exc
        device = profile.get_device()
        self.depth_scale_m = float(device.first_depth_sensor().get_depth_scale())
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self.stream_intrinsics = CameraIntrinsics(
            width=int(intr.width), height=int(intr.height), fx=float(intr.fx), fy=float(intr.fy),
            cx=float(intr.ppx), cy=float(intr.ppy),
        )
        model = str(getattr(intr.model, "name", intr.model)).split(".")[-1]
        self._undistort = undistortion_maps(int(intr.width), int(intr.height), float(intr.fx), float(intr.fy),
                                            float(intr.ppx), float(intr.ppy), model, list(intr.coeffs))
        self.distortion = model if self._undistort is not None else "none"
        self.intrinsics = self.stream_intrinsics
        if (cfg.width, cfg.height) != (sw, sh):
            self.intrinsics = self.stream_intrinsics.scaled(cfg.width, cfg.height)
        self.info = {
            "name": str(device.get_info(rs.camera_info.name)),
            "serial": str(device.get_info(rs.camera_info.serial_number)),
            "firmware": str(device.get_info(rs.camera_info.firmware_version)),
        }
        if device.supports(rs.camera_info.usb_type_descriptor):
            self.info["usb"] = str(device.get_info(rs.camera_info.usb_type_descriptor))
        self._filters = []
        if cfg.spatial_filter:
            self._filters.append(rs.spatial_filter())
        if cfg.hole_filling:
            self._filters.append(rs.hole_filling_filter())
        self._pipeline = pipeline
        self._align = rs.align(rs.stream.color)
        self._offset_s = None

    def _next_frameset(self) -> Any:
        # Drain what is queued so the newest frame is used, not one that waited in the queue.
        newest = None
        while True:
            frames = self._pipeline.poll_for_frames()
            if not frames:
                break
            newest = frames
        if newest is None:
            try:
                newest = self._pipeline.wait_for_frames(self.config.frame_timeout_ms)
            except RuntimeError as exc:
                raise WorldInterrupted(f"the RealSense camera sent no frame within {self.config.frame_timeout_ms} "
                                       f"ms ({' '.join(str(exc).split())}): check its USB cable, {RESUME}") from exc
        return newest

    def latest(self) -> CameraCapture:
        """The newest aligned frame (waits up to ``frame_timeout_ms`` when none is queued)."""
        if self._pipeline is None:
            raise RuntimeError("RealSenseCamera.latest() before open()")
        for _ in range(3):
            frames = self._next_frameset()
            host = self._clock()
            aligned = self._align.process(frames)
            depth_frame = aligned.get_depth_frame()
            color_frame = aligned.get_color_frame()
            if depth_frame and color_frame:
                break
        else:
            raise WorldInterrupted(f"the RealSense camera keeps sending incomplete framesets (depth or colour "
                                   f"missing): check its USB cable, {RESUME}")
        # Filtering after alignment also fills the holes that reprojecting depth onto the colour image leaves.
        for f in self._filters:
            depth_frame = f.process(depth_frame).as_depth_frame()
        depth_units = np.asanyarray(depth_frame.get_data())
        rgb: np.ndarray = np.array(np.asanyarray(color_frame.get_data()), dtype=np.uint8, copy=True)
        depth = depth_units.astype(np.float32) * np.float32(self.depth_scale_m)
        assert self.intrinsics is not None
        size = (self.intrinsics.width, self.intrinsics.height)
        if self._undistort is not None:
            import cv2

            # Depth by nearest neighbour: no depths invented across edges; outside the image stays 0 (invalid).
            map_x, map_y = self._undistort
            rgb = cv2.remap(rgb, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            depth = cv2.remap(depth, map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
        if depth.shape[::-1] != size:
            import cv2

            rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
            depth = cv2.resize(depth, size, interpolation=cv2.INTER_NEAREST)
        device_time = float(frames.get_timestamp()) / 1000.0
        offset = host - device_time
        self._offset_s = offset if self._offset_s is None else min(self._offset_s, offset)
        return CameraCapture(
            rgb=rgb, depth=depth, intrinsics=self.intrinsics, device_time_s=device_time, host_time_s=host,
            capture_time_s=device_time + self._offset_s, frame_number=int(frames.get_frame_number()),
        )

    def close(self) -> None:
        """Stop the streams. Idempotent."""
        pipeline, self._pipeline = self._pipeline, None
        if pipeline is not None:
            pipeline.stop()

    def __enter__(self) -> RealSenseCamera:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


"""Fake ``pyrealsense2`` (test code; see tests/hardware/fakes/README.md).

The names, call signatures and units of the parts of librealsense's Python API the project uses: ``context``,
``config.enable_stream(stream, width, height, format, framerate)``, ``pipeline.start / poll_for_frames /
wait_for_frames(timeout_ms) / stop``, ``align(stream.color).process(frames)``, stream profiles with
``get_intrinsics()`` (fx, fy, ppx, ppy in pixels), ``first_depth_sensor().get_depth_scale()`` (metres per z16
unit), ``frames.get_timestamp()`` (milliseconds), ``spatial_filter`` and ``hole_filling_filter``.

Behind it, ``FakeD435i`` devices (register them in ``DEVICES``) render a scene given in the colour camera's
optical frame (metres): a plane at ``plane_depth_m`` and fronto-parallel boxes. The raw depth stream has its own
intrinsics and sits ``baseline_m`` to the colour camera's left, so only an aligned depth matches the colour image.
Frames are produced at ``fps`` on the device's clock (injectable).

The colour stream reports librealsense's ``distortion.inverse_brown_conrady`` model, as a D435i does, with the
device's ``color_coeffs`` (zero by default), and renders through them: a pixel shows what its distorted ray
(``rs2_deproject_pixel_to_point``'s formula) hits. ``unplug()`` makes the camera stop sending frames, as a pulled
USB cable does: ``poll_for_frames`` returns nothing, ``wait_for_frames`` raises after its time-out.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


class _Error(RuntimeError):
    """librealsense raises RuntimeError (pyrealsense2 has no public error class)."""


class _Named:
    def __init__(self, kind: str, name: str) -> None:
        self.kind, self.name = kind, name

    def __repr__(self) -> str:
        return f"{self.kind}.{self.name}"


class stream:
    depth = _Named("stream", "depth")
    color = _Named("stream", "color")
    infrared = _Named("stream", "infrared")


class format:
    z16 = _Named("format", "z16")
    rgb8 = _Named("format", "rgb8")
    bgr8 = _Named("format", "bgr8")
    y8 = _Named("format", "y8")


class distortion:
    none = _Named("distortion", "none")
    modified_brown_conrady = _Named("distortion", "modified_brown_conrady")
    inverse_brown_conrady = _Named("distortion", "inverse_brown_conrady")
    ftheta = _Named("distortion", "ftheta")
    brown_conrady = _Named("distortion", "brown_conrady")
    kannala_brandt4 = _Named("distortion", "kannala_brandt4")


class camera_info:
    name = _Named("camera_info", "name")
    serial_number = _Named("camera_info", "serial_number")
    firmware_version = _Named("camera_info", "firmware_version")
    product_line = _Named("camera_info", "product_line")
    usb_type_descriptor = _Named("camera_info", "usb_type_descriptor")


class intrinsics:
    def __init__(self, width: int, height: int, fx: float, fy: float, ppx: float, ppy: float) -> None:
        self.width, self.height, self.fx, self.fy, self.ppx, self.ppy = width, height, fx, fy, ppx, ppy
        self.coeffs = [0.0] * 5
        self.model = distortion.none


@dataclass
class FakeBox:
    """A fronto-parallel rectangle in the colour camera frame: x0..x1, y0..y1 at depth z (metres)."""

    x0: float
    x1: float
    y0: float
    y1: float
    z: float
    rgb: tuple[int, int, int] = (200, 30, 30)


@dataclass
class FakeD435i:
    serial: str = "FAKE-D435I-0001"
    firmware: str = "5.15.1"
    depth_scale: float = 0.001
    fps_modes: tuple[int, ...] = (6, 15, 30, 60)
    sizes: tuple[tuple[int, int], ...] = ((424, 240), (640, 480), (848, 480), (1280, 720))
    color_fx_640: float = 615.3
    color_center_640: tuple[float, float] = (321.2, 238.7)
    depth_fx_640: float = 385.0
    baseline_m: float = 0.015
    plane_depth_m: float = 0.5
    boxes: list[FakeBox] = field(default_factory=list)
    # Aligned-depth pixels (columns) left invalid, as reprojection leaves at the image border.
    invalid_columns: int = 0
    clock: Callable[[], float] = time.monotonic
    timestamp_origin_ms: float = 1.7e12
    color_coeffs: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    unplugged: bool = False

    def unplug(self) -> None:
        self.unplugged = True

    def color_intrinsics(self, w: int, h: int) -> intrinsics:
        s = h / 480.0  # wider modes see more to the sides at the same vertical field of view; square pixels
        out = intrinsics(w, h, self.color_fx_640 * s, self.color_fx_640 * s,
                         self.color_center_640[0] * s + (w - 640.0 * s) / 2.0, self.color_center_640[1] * s)
        out.model, out.coeffs = distortion.inverse_brown_conrady, list(self.color_coeffs)
        return out

    def depth_intrinsics(self, w: int, h: int) -> intrinsics:
        s = h / 480.0
        return intrinsics(w, h, self.depth_fx_640 * s, self.depth_fx_640 * s, (w - 1) / 2.0, (h - 1) / 2.0)

    def render(self, intr: intrinsics, shift_x: float) -> tuple[np.ndarray, np.ndarray]:
        """Depth (metres) and colour of the scene seen by a camera ``shift_x`` metres along the colour x axis."""
        key = (intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy, intr.model.name, tuple(intr.coeffs),
               shift_x, self.plane_depth_m,
               tuple((b.x0, b.x1, b.y0, b.y1, b.z, b.rgb) for b in self.boxes))
        cache = self.__dict__.setdefault("_cache", {})
        if key not in cache:
            if len(cache) > 8:
                cache.clear()
            cache[key] = self._render(intr, shift_x)
        depth, rgb = cache[key]
        return depth.copy(), rgb.copy()

    def _render(self, intr: intrinsics, shift_x: float) -> tuple[np.ndarray, np.ndarray]:
        u = (np.arange(intr.width) - intr.ppx) / intr.fx
        v = (np.arange(intr.height) - intr.ppy) / intr.fy
        uu, vv = np.meshgrid(u, v)
        if intr.model is distortion.inverse_brown_conrady:
            k1, k2, p1, p2, k3 = intr.coeffs
            r2 = uu * uu + vv * vv
            f = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
            uu, vv = (uu * f + 2 * p1 * uu * vv + p2 * (r2 + 2 * uu * uu),
                      vv * f + 2 * p2 * uu * vv + p1 * (r2 + 2 * vv * vv))
        depth = np.full((intr.height, intr.width), self.plane_depth_m, dtype=np.float64)
        rgb = np.full((intr.height, intr.width, 3), 128, dtype=np.uint8)
        for box in sorted(self.boxes, key=lambda b: -b.z):
            x, y = uu * box.z + shift_x, vv * box.z
            hit = (x >= box.x0) & (x <= box.x1) & (y >= box.y0) & (y <= box.y1) & (box.z < depth)
            depth[hit] = box.z
            rgb[hit] = box.rgb
        return depth, rgb


DEVICES: list[FakeD435i] = []
QUEUE_SIZE = 2


class depth_sensor:
    def __init__(self, dev: FakeD435i) -> None:
        self._dev = dev

    def get_depth_scale(self) -> float:
        return self._dev.depth_scale


class device:
    def __init__(self, dev: FakeD435i) -> None:
        self._dev = dev

    def get_info(self, info: _Named) -> str:
        values = {"name": "Intel RealSense D435I", "serial_number": self._dev.serial,
                  "firmware_version": self._dev.firmware, "product_line": "D400", "usb_type_descriptor": "3.2"}
        return values[info.name]

    def supports(self, info: _Named) -> bool:
        return True

    def first_depth_sensor(self) -> depth_sensor:
        return depth_sensor(self._dev)


class context:
    def query_devices(self) -> list[device]:
        return [device(d) for d in DEVICES]


class config:
    def __init__(self) -> None:
        self.streams: dict[str, tuple[int, int, _Named, int]] = {}
        self.serial: str | None = None

    def enable_stream(self, stream_type: _Named, width: int, height: int, format: _Named, framerate: int) -> None:
        self.streams[stream_type.name] = (width, height, format, framerate)

    def enable_device(self, serial: str) -> None:
        self.serial = serial


class video_stream_profile:
    def __init__(self, intr: intrinsics, fmt: _Named, fps: int) -> None:
        self._intr, self._fmt, self._fps = intr, fmt, fps

    def as_video_stream_profile(self) -> video_stream_profile:
        return self

    def get_intrinsics(self) -> intrinsics:
        return self._intr

    def format(self) -> _Named:
        return self._fmt

    def fps(self) -> int:
        return self._fps


class pipeline_profile:
    def __init__(self, dev: FakeD435i, streams: dict[str, video_stream_profile]) -> None:
        self._dev, self._streams = dev, streams

    def get_device(self) -> device:
        return device(self._dev)

    def get_stream(self, stream_type: _Named) -> video_stream_profile:
        return self._streams[stream_type.name]


class frame:
    def __init__(self, data: np.ndarray | None, timestamp_ms: float, number: int, kind: str,
                 intr: intrinsics | None = None) -> None:
        self._data, self._ts, self._n, self.kind, self._intr = data, timestamp_ms, number, kind, intr

    def __bool__(self) -> bool:
        return self._data is not None

    def get_data(self) -> np.ndarray:
        if self._data is None:
            raise _Error("null frame")
        return self._data

    def get_timestamp(self) -> float:
        return self._ts

    def get_frame_number(self) -> int:
        return self._n

    def get_width(self) -> int:
        return int(self.get_data().shape[1])

    def get_height(self) -> int:
        return int(self.get_data().shape[0])

    def as_depth_frame(self) -> frame:
        if self.kind != "depth":
            raise _Error("not a depth frame")
        return self


depth_frame = frame
video_frame = frame


class composite_frame:
    def __init__(self, frames: dict[str, frame] | None, timestamp_ms: float = 0.0, number: int = 0,
                 aligned: bool = False) -> None:
        self._frames, self._ts, self._n, self.aligned = frames, timestamp_ms, number, aligned
        self.device: FakeD435i | None = None

    def __bool__(self) -> bool:
        return self._frames is not None

    def get_depth_frame(self) -> frame:
        return self._frames.get("depth") or frame(None, 0, 0, "depth")  # type: ignore[union-attr]

    def get_color_frame(self) -> frame:
        return self._frames.get("color") or frame(None, 0, 0, "color")  # type: ignore[union-attr]

    def get_timestamp(self) -> float:
        return self._ts

    def get_frame_number(self) -> int:
        return self._n

    def size(self) -> int:
        return 0 if self._frames is None else len(self._frames)


frameset = composite_frame


class pipeline:
    def __init__(self, ctx: context | None = None) -> None:
        self._dev: FakeD435i | None = None
        self._cfg: config | None = None
        self._delivered = -1
        self._t0 = 0.0

    def start(self, cfg: config | None = None) -> pipeline_profile:
        cfg = cfg or config()
        candidates = [d for d in DEVICES if cfg.serial in (None, d.serial)]
        if not candidates:
            raise _Error("No device connected")
        dev = candidates[0]
        profiles = {}
        for name, (w, h, fmt, fps) in cfg.streams.items():
            if (w, h) not in dev.sizes or fps not in dev.fps_modes:
                raise _Error("Couldn't resolve requests")
            intr = dev.color_intrinsics(w, h) if name == "color" else dev.depth_intrinsics(w, h)
            profiles[name] = video_stream_profile(intr, fmt, fps)
        if profiles["depth"].format().name != "z16":
            raise _Error("Couldn't resolve requests")
        self._dev, self._cfg, self._profiles = dev, cfg, profiles
        self._t0 = dev.clock()
        self._delivered = -1
        return pipeline_profile(dev, profiles)

    def _due(self) -> int:
        assert self._dev is not None
        fps = self._profiles["color"].fps()
        return math.floor((self._dev.clock() - self._t0) * fps + 1e-9)

    def _make(self, n: int) -> composite_frame:
        dev = self._dev
        assert dev is not None
        fps = self._profiles["color"].fps()
        ts = dev.timestamp_origin_ms + n * 1000.0 / fps
        di = self._profiles["depth"].get_intrinsics()
        ci = self._profiles["color"].get_intrinsics()
        depth_m, _ = dev.render(di, -dev.baseline_m)
        _, rgb = dev.render(ci, 0.0)
        units = np.round(depth_m / dev.depth_scale).astype(np.uint16)
        color_data = rgb if self._profiles["color"].format().name == "rgb8" else rgb[..., ::-1].copy()
        frames = {"depth": frame(units, ts, n, "depth", di), "color": frame(color_data, ts, n, "color", ci)}
        out = composite_frame(frames, ts, n)
        out.device = dev
        return out

    def poll_for_frames(self) -> composite_frame:
        if self._dev is None:
            raise _Error("poll_for_frames cannot be called before start()")
        if self._dev.unplugged:
            return composite_frame(None)
        due = self._due()
        if due <= self._delivered:
            return composite_frame(None)
        # Like librealsense's pipeline, only the newest QUEUE_SIZE framesets wait; older ones are dropped.
        self._delivered = max(self._delivered + 1, due - QUEUE_SIZE + 1)
        return self._make(self._delivered)

    def wait_for_frames(self, timeout_ms: int = 5000) -> composite_frame:
        if self._dev is not None and self._dev.unplugged:
            raise _Error(f"Frame didn't arrive within {timeout_ms}")
        frames = self.poll_for_frames()
        if not frames:
            # The fake's frames come from the device clock; without a frame due, hand out the next one.
            self._delivered += 1
            frames = self._make(self._delivered)
        return frames

    def stop(self) -> None:
        if self._dev is None:
            raise _Error("stop() cannot be called before start()")
        self._dev = None


class align:
    """Reprojects the depth onto the ``align_to`` (colour) stream: the fake renders the scene in colour's frame."""

    def __init__(self, align_to: _Named) -> None:
        if align_to.name != "color":
            raise _Error("the fake aligns to colour only")
        self._to = align_to

    def process(self, frames: composite_frame) -> composite_frame:
        color = frames.get_color_frame()
        depth = frames.get_depth_frame()
        dev = frames.device
        ci = color._intr
        assert ci is not None
        depth_m, _ = dev.render(ci, 0.0)
        units = np.round(depth_m / dev.depth_scale).astype(np.uint16)
        if dev.invalid_columns:
            units[:, : dev.invalid_columns] = 0
        aligned_depth = frame(units, depth.get_timestamp(), depth.get_frame_number(), "depth", ci)
        return composite_frame({"depth": aligned_depth, "color": color}, frames.get_timestamp(),
                               frames.get_frame_number(), aligned=True)


class spatial_filter:
    """Edge-preserving smoothing; the fake: a 3x3 mean over valid (non-zero) neighbours."""

    def process(self, f: frame) -> frame:
        d = f.get_data().astype(np.float64)
        valid = (d > 0).astype(np.float64)
        pad_d, pad_v = np.pad(d, 1), np.pad(valid, 1)
        h, w = d.shape
        s = sum(pad_d[i:i + h, j:j + w] for i in range(3) for j in range(3))
        n = sum(pad_v[i:i + h, j:j + w] for i in range(3) for j in range(3))
        out = np.where((d > 0) & (n > 0), s / np.maximum(n, 1), 0.0)
        return frame(np.round(out).astype(np.uint16), f.get_timestamp(), f.get_frame_number(), "depth", f._intr)


class hole_filling_filter:
    """Fills invalid (zero) pixels; mode 1 (the default, "farest_from_around") from the farthest valid neighbour,
    repeated until no hole is left."""

    def __init__(self, mode: int = 1) -> None:
        self.mode = mode

    def process(self, f: frame) -> frame:
        d = f.get_data().copy()
        for _ in range(max(d.shape)):
            holes = d == 0
            if not holes.any():
                break
            pad = np.pad(d, 1)
            h, w = d.shape
            around = np.stack([pad[0:h, 1:w + 1], pad[2:h + 2, 1:w + 1], pad[1:h + 1, 0:w], pad[1:h + 1, 2:w + 2]])
            d = np.where(holes, around.max(axis=0), d)
        return frame(d, f.get_timestamp(), f.get_frame_number(), "depth", f._intr)


def _rs_version() -> str:
    return "2.55.1-fake"


__version__ = _rs_version()

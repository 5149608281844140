"""Rendering helpers for the PyBullet world: renderer selection, pinhole cameras, depth linearisation, noise.

Camera poses are ``base_T_camera`` 4x4 transforms in the OpenCV convention (x right, y down, z forward),
the same as ``vosa.camera.RGBDFrame``; this module turns them into pybullet's OpenGL view matrices.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import importlib.util
import os
import struct
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from study.errors import UserError
from vosa.camera import CameraIntrinsics

# D435i-like depth model: RMS error grows with the square of the distance (stereo disparity), plus a floor.
DEPTH_NOISE_FLOOR_M = 0.0005
DEPTH_NOISE_QUADRATIC = 0.004  # 1/m: sigma = floor + k z^2 (0.9 mm at 0.4 m, 4.5 mm at 1 m)
DEPTH_MIN_M = 0.28  # the D435i's minimum range: closer surfaces read 0
DEPTH_MAX_M = 3.0
DEPTH_DROPOUT = 0.01  # fraction of pixels that read 0 at random (specular spots, stereo holes)
NEAR_PLANE_M = 0.02
FAR_PLANE_M = 3.5


def _flush_c_streams() -> None:
    # printf output sits in the C library's buffer (a whole block when fd 1 is a pipe): flushed while still
    # redirected, it goes to /dev/null; left there, it would come out later on the restored stream.
    with contextlib.suppress(OSError, AttributeError, TypeError):
        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence what C code writes to the process's stdout and stderr (fds 1 and 2) inside the block.

    pybullet prints "pybullet build time: ..." at import, its EGL plugin "EGL device choice: ..." at load,
    "ven = ..." at the first renders and "Destroy EGL OpenGL window." at disconnect, straight to those fds,
    which would land on the participant's terminal. Python's own streams are flushed first, so nothing of
    ours written before the block is lost; keep the block to the pybullet call alone, since other threads'
    output (a live status display) would be silenced with it.
    """
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, OSError, ValueError):
            stream.flush()
    _flush_c_streams()
    saved: list[tuple[int, int]] = []
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
            except OSError:  # that fd is closed: nothing to silence there
                continue
            os.dup2(devnull, fd)
        yield
    finally:
        _flush_c_streams()
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


# Imported here, silenced: the import itself prints the build-time banner. The other modules take pybullet
# from here, as ``p`` (a name bound by assignment is exported; one bound by ``import ... as p`` is not).
with quiet_stdout():
    import pybullet

p = pybullet


def connect(mode: int) -> int:
    """``p.connect(mode)`` without its console output; the client id (negative: it failed)."""
    with quiet_stdout():
        return int(p.connect(mode))


def disconnect(client: int) -> None:
    """Disconnect ``client`` if it is still connected, without its console output (the EGL plugin's)."""
    if p.isConnected(client):
        with quiet_stdout():
            p.disconnect(client)


def load_egl_plugin(client: int) -> int:
    """Load PyBullet's EGL renderer plugin into ``client``; the plugin id, or -1 when it does not load.

    Must run before any body is created (the plugin only sees bodies loaded after it).
    """
    spec = importlib.util.find_spec("eglRenderer")
    if spec is None or spec.origin is None:
        return -1
    with quiet_stdout():
        plugin = p.loadPlugin(spec.origin, "_eglRendererPlugin", physicsClientId=client)
    return int(plugin)


# The EGL plugin (bullet3's GLInstancingRenderer) draws every frame twice: first the scene's depth from the light
# into a 4096 x 4096 shadow map, whose mipmaps it then regenerates, and only then the camera's view. getCameraImage's
# ``shadow`` argument does not reach that pass; a file-local flag of the plugin, ``useShadowMap``, does. With
# llvmpipe the pass is about three quarters of a 320 x 240 frame's CPU.
EGL_SHADOW_FLAG = b"useShadowMap"
LLVMPIPE_THREADS_ENV = "LP_NUM_THREADS"  # Mesa's llvmpipe: rasterising threads, read when a renderer starts


def _elf_symbol(path: str, name: bytes) -> tuple[int, int] | None:
    """(address relative to the load base, size in bytes) of symbol ``name`` in the 64-bit little-endian ELF
    file ``path``'s full symbol table (``.symtab``, which also lists file-local symbols); None if absent."""
    with open(path, "rb") as fh:
        data = fh.read()
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        return None
    (section_offset,) = struct.unpack_from("<Q", data, 0x28)
    entry_size, count = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, section_offset + i * entry_size) for i in range(count)]
    for _, kind, _, _, offset, size, link, _, _, symbol_size in sections:
        if kind != 2 or symbol_size != 24:  # SHT_SYMTAB of Elf64_Sym entries
            continue
        names = sections[link][4]
        for entry in range(offset, offset + size, symbol_size):
            name_at, _, _, _, value, length = struct.unpack_from("<IBBHQQ", data, entry)
            start = names + name_at
            if data[start:data.index(b"\0", start)] == name:
                return value, length
    return None


@functools.lru_cache(maxsize=4)
def _shadow_flag_symbol(path: str, mtime_ns: int) -> tuple[int, int] | None:
    """``_elf_symbol`` of the shadow flag, read once per file version (``mtime_ns``): a world per participant
    would otherwise read the 12 MB plugin each time."""
    return _elf_symbol(path, EGL_SHADOW_FLAG)


def _load_base(path: str) -> int | None:
    """Where ``path`` (a shared library this process has loaded) is mapped: its first mapping's address."""
    real = os.path.realpath(path)
    with open("/proc/self/maps") as maps:
        for line in maps:
            fields = line.split()
            if len(fields) >= 6 and int(fields[2], 16) == 0 and os.path.realpath(fields[5]) == real:
                return int(fields[0].split("-")[0], 16)
    return None


class EglShadowPass:
    """The loaded EGL plugin's shadow-pass flag (``set``; ``render`` switches it off for one render and back on).
    Made by ``egl_shadow_pass``; valid while the client that loaded the plugin is connected (it keeps it mapped)."""

    def __init__(self, flag: ctypes.c_uint8) -> None:
        self._flag = flag

    def set(self, on: bool) -> None:
        """Draw the next EGL renders with (True, the plugin's default) or without the shadow pass."""
        want = int(on)
        if self._flag.value != want:
            self._flag.value = want

    @property
    def on(self) -> bool:
        return bool(self._flag.value)


@contextlib.contextmanager
def _shadow_pass_off(switch: EglShadowPass | None) -> Iterator[None]:
    """The block drawn without the shadow pass, the plugin's default back after it (None: nothing to switch)."""
    if switch is None:
        yield
        return
    switch.set(False)
    try:
        yield
    finally:
        switch.set(True)


def egl_shadow_pass() -> EglShadowPass | None:
    """The shadow-pass switch of the EGL plugin ``load_egl_plugin`` loaded; None where it cannot be found (the
    plugin not loaded, no ``.symtab``, not Linux, or the flag not a bool), so nothing is written blindly."""
    spec = importlib.util.find_spec("eglRenderer")
    if spec is None or spec.origin is None or not os.path.exists("/proc/self/maps"):
        return None
    symbol = _shadow_flag_symbol(spec.origin, os.stat(spec.origin).st_mtime_ns)
    base = _load_base(spec.origin)
    if symbol is None or symbol[1] != 1 or base is None:
        return None
    flag = ctypes.c_uint8.from_address(base + symbol[0])
    return EglShadowPass(flag) if flag.value in (0, 1) else None


def choose_renderer(client: int, renderer: str, gui: bool, shadows: bool, settings_name: str,
                    threads: int | None = None) -> tuple[str, int, EglShadowPass | None]:
    """The renderer of a world on ``client``: its name ("opengl" with a window, "egl" or "tiny"), pybullet's
    renderer id and, with EGL, the plugin's shadow-pass switch. renderer: "auto" (EGL where its plugin loads,
    else the TinyRenderer), "egl" or "tiny". shadows: whether the world's perception frames keep the shadow
    pass (``SimSettings.wrist_shadows``, of the preset ``settings_name``): without it, an EGL renderer whose
    switch cannot be found is refused, since its frames would not be the preset's. threads: llvmpipe's
    rasterising threads (``LP_NUM_THREADS``, set unless the environment has it; None: Mesa's default)."""
    if gui:
        return "opengl", p.ER_BULLET_HARDWARE_OPENGL, None
    if threads is not None and renderer in ("auto", "egl"):
        os.environ.setdefault(LLVMPIPE_THREADS_ENV, str(threads))
    if renderer in ("auto", "egl") and load_egl_plugin(client) >= 0:
        switch = egl_shadow_pass()
        if switch is None and not shadows:
            raise UserError(f"simulation settings {settings_name!r}: this pybullet's EGL renderer has no shadow-pass "
                            "flag to switch off (pybullet 3.2.7 has one); use the full preset (VOSA_SIM_SETTINGS=full) "
                            "or renderer 'tiny'")
        return "egl", p.ER_BULLET_HARDWARE_OPENGL, switch
    if renderer == "egl":
        raise UserError("the EGL renderer plugin did not load here; use renderer 'auto' or 'tiny'")
    return "tiny", p.ER_TINY_RENDERER, None


@dataclass(frozen=True)
class RenderResult:
    """One rendered view: rgb (H, W, 3) uint8, depth (H, W) float32 metres (noise-free, 0 beyond far),
    segmentation (H, W) int32 body ids (-1 background)."""

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray


def view_matrix(base_T_camera: np.ndarray) -> list[float]:
    """pybullet view matrix for an OpenCV-convention camera pose (x right, y down, z forward)."""
    eye = base_T_camera[:3, 3]
    forward = base_T_camera[:3, 2]
    up = -base_T_camera[:3, 1]
    return list(p.computeViewMatrix(eye.tolist(), (eye + forward).tolist(), up.tolist()))


def projection_matrix(intr: CameraIntrinsics, near: float = NEAR_PLANE_M, far: float = FAR_PLANE_M) -> list[float]:
    """OpenGL projection (column-major, as pybullet wants) reproducing the pinhole ``intr`` exactly."""
    w, h = intr.width, intr.height
    m = np.zeros((4, 4))
    m[0, 0] = 2.0 * intr.fx / w
    m[1, 1] = 2.0 * intr.fy / h
    # Principal point offsets; OpenGL's y points up while image rows go down, hence the sign on cy.
    m[0, 2] = 1.0 - 2.0 * intr.cx / w
    m[1, 2] = 2.0 * intr.cy / h - 1.0
    m[2, 2] = -(far + near) / (far - near)
    m[2, 3] = -2.0 * far * near / (far - near)
    m[3, 2] = -1.0
    return m.T.reshape(-1).tolist()


def render(
    client: int,
    base_T_camera: np.ndarray,
    intr: CameraIntrinsics,
    renderer: int,
    near: float = NEAR_PLANE_M,
    far: float = FAR_PLANE_M,
    shadow: bool = False,
    segmentation: bool = True,
    quiet: bool = False,
    without_shadow_pass: EglShadowPass | None = None,
) -> RenderResult:
    """Render ``intr``-sized RGB, metric z-depth and (unless ``segmentation`` is False, which saves about a
    fifth of the frame's cost) the segmentation from ``base_T_camera``. ``quiet``: silence the C-level
    console output around the call (the EGL renderer prints on a client's first renders).
    ``without_shadow_pass``: the EGL plugin's switch, to draw this render alone without its shadow pass."""
    with quiet_stdout() if quiet else contextlib.nullcontext(), _shadow_pass_off(without_shadow_pass):
        images = p.getCameraImage(
            intr.width,
            intr.height,
            viewMatrix=view_matrix(base_T_camera),
            projectionMatrix=projection_matrix(intr, near, far),
            renderer=renderer,
            shadow=int(shadow),
            lightDirection=[0.4, 0.3, 1.0],
            flags=0 if segmentation else p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=client,
        )
    _, _, rgba, zbuf, seg = images
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(intr.height, intr.width, 4)[:, :, :3].copy()
    zb = np.asarray(zbuf, dtype=np.float64).reshape(intr.height, intr.width)
    # OpenGL depth buffer in [0, 1] -> distance along the optical axis.
    depth = far * near / (far - (far - near) * zb)
    depth[zb >= 1.0 - 1e-7] = 0.0
    if segmentation:
        labels = np.asarray(seg, dtype=np.int32).reshape(intr.height, intr.width)
    else:
        labels = np.full((intr.height, intr.width), -1, dtype=np.int32)
    return RenderResult(rgb, depth.astype(np.float32), labels)


def sensor_depth(depth: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
    """Turn ideal depth (m) into what a D435i reports: noise growing with distance, random dropouts,
    0 inside the minimum range and beyond the maximum. ``rng`` None: no noise, no dropouts."""
    z = np.asarray(depth, dtype=np.float32)
    valid = (z >= DEPTH_MIN_M) & (z <= DEPTH_MAX_M)
    if rng is not None:
        # float32 throughout: this runs on every frame of a VOSA attempt.
        noise = rng.standard_normal(z.shape, dtype=np.float32)
        noise *= np.float32(DEPTH_NOISE_QUADRATIC) * z * z + np.float32(DEPTH_NOISE_FLOOR_M)
        z = z + noise
        valid &= rng.random(z.shape, dtype=np.float32) >= np.float32(DEPTH_DROPOUT)
    return np.where(valid, z, np.float32(0.0))


def look_at(eye: np.ndarray, target: np.ndarray, world_up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """base_T_camera (OpenCV axes) for a camera at ``eye`` looking at ``target`` with image up ~ ``world_up``."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(world_up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2], t[:3, 3] = x, y, z, eye
    return t


def project_points(base_T_camera: np.ndarray, intr: CameraIntrinsics, points: np.ndarray) -> np.ndarray:
    """Pixel coordinates (N, 2) of base-frame ``points`` (N, 3); rows with NaN for points behind the camera."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    r, t = base_T_camera[:3, :3], base_T_camera[:3, 3]
    cam = (pts - t) @ r  # r^T (p - t) for each row
    out = np.full((len(pts), 2), np.nan)
    front = cam[:, 2] > 1e-6
    out[front, 0] = intr.fx * cam[front, 0] / cam[front, 2] + intr.cx
    out[front, 1] = intr.fy * cam[front, 1] / cam[front, 2] + intr.cy
    return out

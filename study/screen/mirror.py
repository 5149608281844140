"""Copy what a PyBullet client shows (its bodies' visual shapes and their poses) into another client.

The participant's window renders in its own process, so that rendering never holds up the control loop
(an EGL context cannot be shared with a second thread of the simulating process: it crashes). The simulating
side reads ``visual_parts(client)`` once per layout and ``part_poses(client, parts)`` every control tick; the
window rebuilds the parts as collision-free bodies in its own client (``MirrorScene``) and moves them.

Poses are world (base-frame) poses in metres, quaternions x, y, z, w. pybullet gives a visual shape's frame
relative to its link's URDF frame (``getLinkState``'s fifth and sixth values), while a base's pose is that of
its centre of mass, so a base's shapes are first taken back through its inertial frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from study.worlds.sim_render import p

POSE_WIDTH = 7  # x, y, z, qx, qy, qz, qw


@dataclass(frozen=True)
class VisualPart:
    """One visual shape of one link: geometry (pybullet's GEOM_*), dimensions as ``getVisualShapeData`` gives
    them (box: full extents; sphere: radius first; cylinder and capsule: length, radius; mesh: scale), the mesh
    file (meshes only), the shape's frame in its link's frame, and its colour (RGBA, 0-1). link_origin: the
    link's frame in the pose ``part_poses`` reads for it (a base: its URDF frame in its centre-of-mass frame;
    a link: identity)."""

    body: int
    link: int
    geometry: int
    dimensions: tuple[float, float, float]
    mesh: str
    local_position: tuple[float, float, float]
    local_orientation: tuple[float, float, float, float]
    rgba: tuple[float, float, float, float]
    link_origin: tuple[tuple[float, float, float], tuple[float, float, float, float]] = ((0, 0, 0), (0, 0, 0, 1))


def visual_parts(client: int) -> list[VisualPart]:
    """Every visual shape of every body in ``client``, in body then link order."""
    parts = []
    for i in range(p.getNumBodies(physicsClientId=client)):
        uid = p.getBodyUniqueId(i, physicsClientId=client)
        inertial = p.getDynamicsInfo(uid, -1, physicsClientId=client)
        base_origin = p.invertTransform(inertial[3], inertial[4])
        for row in p.getVisualShapeData(uid, physicsClientId=client):
            mesh = row[4].decode(errors="replace") if isinstance(row[4], bytes) else str(row[4])
            size, rgba = row[3], row[7]
            parts.append(VisualPart(
                body=int(row[0]), link=int(row[1]), geometry=int(row[2]),
                dimensions=(float(size[0]), float(size[1]), float(size[2])), mesh=mesh,
                local_position=tuple(row[5]), local_orientation=tuple(row[6]),
                rgba=(float(rgba[0]), float(rgba[1]), float(rgba[2]), float(rgba[3])),
                link_origin=base_origin if row[1] == -1 else ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
            ))  # fmt: skip
    return parts


def layout_key(client: int) -> tuple[int, ...]:
    """The client's body ids: a change (a reset, an object brought in) means the parts must be read again."""
    return tuple(p.getBodyUniqueId(i, physicsClientId=client) for i in range(p.getNumBodies(physicsClientId=client)))


def part_poses(client: int, parts: list[VisualPart]) -> np.ndarray:
    """(N, 7) float32: each part's world pose now (position m, quaternion xyzw)."""
    frames: dict[tuple[int, int], tuple[tuple[float, ...], tuple[float, ...]]] = {}
    links_of: dict[int, list[int]] = {}
    for part in parts:
        links_of.setdefault(part.body, [])
        if part.link >= 0 and part.link not in links_of[part.body]:
            links_of[part.body].append(part.link)
    for body, links in links_of.items():
        frames[(body, -1)] = p.getBasePositionAndOrientation(body, physicsClientId=client)
        if links:
            for link, state in zip(links, p.getLinkStates(body, links, physicsClientId=client), strict=True):
                frames[(body, link)] = (state[4], state[5])
    out = np.empty((len(parts), POSE_WIDTH), dtype=np.float32)
    for k, part in enumerate(parts):
        pos, orn = frames[(part.body, part.link)]
        if part.link == -1:
            pos, orn = p.multiplyTransforms(pos, orn, *part.link_origin)
        world_pos, world_orn = p.multiplyTransforms(pos, orn, part.local_position, part.local_orientation)
        out[k, :3] = world_pos
        out[k, 3:] = world_orn
    return out


def interpolate_poses(before: np.ndarray, after: np.ndarray, fraction: float) -> np.ndarray:
    """Poses ``fraction`` (0-1) of the way from ``before`` to ``after``: positions linearly, quaternions by
    normalised linear interpolation along the shorter arc (the steps between control ticks are small)."""
    f = float(min(1.0, max(0.0, fraction)))
    out = np.empty_like(after)
    out[:, :3] = (1.0 - f) * before[:, :3] + f * after[:, :3]
    qa, qb = before[:, 3:], after[:, 3:].copy()
    qb[np.sum(qa * qb, axis=1) < 0] *= -1.0
    q = (1.0 - f) * qa + f * qb
    out[:, 3:] = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
    return out


class MirrorScene:
    """The parts rebuilt in ``client`` as static, collision-free bodies, moved with ``set_poses``."""

    def __init__(self, client: int) -> None:
        self.client = client
        self.parts: list[VisualPart] = []
        self._bodies: list[int] = []

    def build(self, parts: list[VisualPart]) -> None:
        """Replace whatever was mirrored with ``parts`` (a part whose shape pybullet cannot make is left out)."""
        c = self.client
        p.resetSimulation(physicsClientId=c)
        self.parts = list(parts)
        self._bodies = [self._make(part) for part in parts]

    def _make(self, part: VisualPart) -> int:
        c, d, g = self.client, part.dimensions, part.geometry
        colour = list(part.rgba)
        if g == p.GEOM_BOX:
            shape = p.createVisualShape(g, halfExtents=[v / 2.0 for v in d], rgbaColor=colour, physicsClientId=c)
        elif g == p.GEOM_SPHERE:
            shape = p.createVisualShape(g, radius=d[0], rgbaColor=colour, physicsClientId=c)
        elif g in (p.GEOM_CYLINDER, p.GEOM_CAPSULE):
            shape = p.createVisualShape(g, radius=d[1], length=d[0], rgbaColor=colour, physicsClientId=c)
        elif g == p.GEOM_MESH and part.mesh:
            shape = p.createVisualShape(g, fileName=part.mesh, meshScale=list(d), rgbaColor=colour, physicsClientId=c)
        elif g == p.GEOM_PLANE:
            shape = p.createVisualShape(p.GEOM_BOX, halfExtents=[20.0, 20.0, 0.001], rgbaColor=colour,
                                        physicsClientId=c)  # fmt: skip
        else:
            return -1
        if shape < 0:
            return -1
        return int(p.createMultiBody(0.0, -1, shape, physicsClientId=c))

    def set_poses(self, poses: np.ndarray) -> None:
        """Move every part to its pose in ``poses`` ((N, 7), the order of ``build``'s parts)."""
        for uid, pose in zip(self._bodies, poses, strict=True):
            if uid >= 0:
                p.resetBasePositionAndOrientation(
                    uid, pose[:3].tolist(), pose[3:].tolist(), physicsClientId=self.client
                )

"""Task scenes: what is on the table, what SAG is told, and what counts as success.

A scene is a TOML file in ``protocols/scenes/`` (the protocol names it by path). ``load_scene`` validates it
once, with the reader protocols use (``study.config_file``: unknown keys refused, with a suggestion); every
mistake raises ``ConfigError(file, key, expected, got)`` naming the dotted key. All positions
are metres in the robot's base frame (x forward, y left, z up, origin at the base of joint 1); the table
top is at ``table.height`` (0 in the shipped scenes: the arm stands on the table).

The gripper is held level for the whole task (the orientation the authors' reset joint angles give: tool
axis along base +x, fingers closing along base y), so every object is grasped from the front at
``grasp_height`` (by default its mid-height) and every point the scene names must be reachable that way:
``load_scene`` refuses a scene with a grasp point, SAG goal or placement goal out of the level gripper's
reach (our Gen3 inverse kinematics, ``study.worlds.gen3``, within the joint limits), naming it and how far
out it is.

File layout (see ``protocols/scenes/pick_and_place.toml`` for a complete example)::

    name, description, practice, has_placing, time_limit_s
    placement_lift_m                             # the authors' rule: at grasp, placement goals' z = grasp z + this
    [sensing_pose] joints_deg = [q1, ..., q7]    # the arm's joint angles (degrees, Kinova's 0..360 readings)
    [workspace] min = [..], max = [..]           # an object leaving this box fails the attempt
    [table] height, size = [sx, sy], centre = [x, y]
    [[objects]] name, kind (can|bottle|box), size = [sx, sy, sz], mass, colour = [r, g, b], position = [x, y],
                yaw, friction, present (false: brought in later by the roommate), grasp_height
    [[fixtures]] name, kind (pedestal|shelf), size = [sx, sy, sz], position = [x, y], colour
    [[placements]] name, fixture, position = [x, y, z], radius   # placement intents (TCP release goals)
    [oracle] kind (complete|incomplete|inaccurate), positions = [[x, y, z], ...]
    [[targets]] object, placement                # the ordered sub-goals a participant pursues
    [[roommate]] time_s, action (appear|move), object, position = [x, y]
    [success] rule (all_on_placements|grasp_and_lift|all_on_slots), objects = [..] | object, lift_m
    [perception] crop_min = [..], crop_max = [..]   # VOSA's workspace crop
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from study.config_file import REQUIRED, ConfigTable, Required, parse_toml, read_toml
from study.errors import ConfigError, UserError
from study.scene_geometry import check_geometry
from study.worlds import gen3

if TYPE_CHECKING:
    from vosa.perception import PerceptionConfig

OBJECT_KINDS = ("can", "bottle", "box")
FIXTURE_KINDS = ("pedestal", "shelf")
ORACLE_KINDS = ("complete", "incomplete", "inaccurate")
SUCCESS_RULES = ("all_on_placements", "grasp_and_lift", "all_on_slots")
ROOMMATE_ACTIONS = ("appear", "move")
DEFAULT_TIME_LIMIT_S = 300.0


@dataclass(frozen=True, eq=False)
class SceneObject:
    """A graspable object standing upright on the table.

    kind: can / bottle (cylinders: size[0] is the diameter) or box. size: (3,) m. mass: kg.
    colour: (3,) RGB in [0, 1]. position: (2,) m, the footprint's centre on the table. yaw: radians about z.
    present: on the table at the start (False: the roommate brings it in). grasp_height: m above the
    object's bottom where the level TCP closes on it (default: its mid-height, where the authors' SAG goals
    sit).
    """

    name: str
    kind: str
    size: np.ndarray
    mass: float
    colour: np.ndarray
    position: np.ndarray
    yaw: float = 0.0
    friction: float = 0.7
    present: bool = True
    grasp_height: float = 0.05

    @property
    def height(self) -> float:
        return float(self.size[2])

    def grasp_point(self, table_height: float, position: np.ndarray | None = None) -> np.ndarray:
        """(3,) m: where the TCP grasps the object standing at ``position`` (default: its start)."""
        xy = self.position if position is None else np.asarray(position)[:2]
        return np.array([xy[0], xy[1], table_height + self.grasp_height])


@dataclass(frozen=True, eq=False)
class Fixture:
    """A static fixture on the table: a wooden pedestal or a shelf (a cabinet whose top holds the slots).

    size: (3,) m, with size[2] the height of its top above the table. position: (2,) m, footprint centre.
    """

    name: str
    kind: str
    size: np.ndarray
    position: np.ndarray
    colour: np.ndarray

    def top_height(self, table_height: float) -> float:
        return table_height + float(self.size[2])


@dataclass(frozen=True, eq=False)
class Placement:
    """A placement intent: ``position`` (3,) m is the TCP goal for releasing an object there.

    fixture: the fixture whose top it is on. radius: m, how far from ``position``'s x-y an object's centre
    may rest and still count as placed there.
    """

    name: str
    fixture: str
    position: np.ndarray
    radius: float = 0.05


@dataclass(frozen=True)
class Target:
    """One sub-goal: grasp ``object``; then (with placing) put it on ``placement`` ("" for grasp-only)."""

    object: str
    placement: str = ""


@dataclass(frozen=True, eq=False)
class RoommateEvent:
    """At ``time_s`` (simulated seconds since reset) the roommate makes ``object`` appear at, or moves it to,
    ``position`` (2,) m on the table. A held object is not moved."""

    time_s: float
    action: str
    object: str
    position: np.ndarray


@dataclass(frozen=True, eq=False)
class Oracle:
    """What SAG is told: ``kind`` (complete / incomplete / inaccurate) and ``positions`` (K, 3) m."""

    kind: str
    positions: np.ndarray


@dataclass(frozen=True)
class SuccessRule:
    """rule: all_on_placements / all_on_slots (``objects`` each resting on a different placement) or
    grasp_and_lift (``objects[0]`` held and raised ``lift_m`` metres above where it stood)."""

    rule: str
    objects: tuple[str, ...]
    lift_m: float = 0.05


@dataclass(frozen=True, eq=False)
class Table:
    """The table: top at ``height`` m, ``size`` (2,) m, centred at ``centre`` (2,) m."""

    height: float
    size: np.ndarray
    centre: np.ndarray
    colour: np.ndarray


@dataclass(frozen=True, eq=False)
class Scene:
    """One task's scene (see the module docstring for the file layout). Units: metres, seconds, kg.

    sensing_joints: (7,) rad, the sensing (reset) posture; sensing_pose: (3,) m, the TCP there (base frame).
    placement_lift_m: the authors' placement-height rule (None: off): when an object is grasped, every
    placement goal's z becomes the grasp height plus this; the placements' own z is the goal before that.
    """

    name: str
    description: str
    practice: bool
    has_placing: bool
    time_limit_s: float
    sensing_pose: np.ndarray
    sensing_joints: np.ndarray
    workspace_min: np.ndarray
    workspace_max: np.ndarray
    table: Table
    objects: tuple[SceneObject, ...]
    fixtures: tuple[Fixture, ...]
    placements: tuple[Placement, ...]
    oracle: Oracle
    targets: tuple[Target, ...]
    roommate: tuple[RoommateEvent, ...]
    success: SuccessRule
    perception_crop_min: np.ndarray
    perception_crop_max: np.ndarray
    source: str = ""
    placement_lift_m: float | None = None

    def object(self, name: str) -> SceneObject:
        """The object called ``name`` (KeyError when absent)."""
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(name)

    def fixture(self, name: str) -> Fixture:
        for f in self.fixtures:
            if f.name == name:
                return f
        raise KeyError(name)

    def placement(self, name: str) -> Placement:
        for p in self.placements:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def placement_intents(self) -> np.ndarray:
        """(P, 3) m: the placement intents' positions, known to SAG and VOSA."""
        if not self.placements:
            return np.zeros((0, 3))
        return np.stack([p.position for p in self.placements])

    @property
    def oracle_goals(self) -> np.ndarray:
        """(K, 3) m: SAG's oracle object list."""
        return self.oracle.positions

    def placement_surface(self, placement: Placement) -> float:
        """Height (m) of the surface a placement's object stands on."""
        return self.fixture(placement.fixture).top_height(self.table.height)


def _vector(r: ConfigTable, name: str, length: int, default: Sequence[float] | Required = REQUIRED,
            positive: bool = False) -> np.ndarray:
    """(length,) floats: a position or size in metres, a colour in [0, 1]."""
    return np.array(r.numbers(name, length, default, positive=positive), dtype=float)


def _positive(r: ConfigTable, name: str, default: float | Required = REQUIRED) -> float:
    return r.number(name, default, low=0, low_open=True)


def _colour(r: ConfigTable) -> np.ndarray:
    c = _vector(r, "colour", 3, default=(0.6, 0.6, 0.6))
    if np.any(c < 0) or np.any(c > 1):
        raise r.error("colour", "3 numbers in [0, 1]", c.tolist())
    return c


def _object(r: ConfigTable) -> SceneObject:
    kind = r.string("kind", choices=OBJECT_KINDS)
    size = _vector(r, "size", 3, positive=True)
    if kind != "box" and abs(size[0] - size[1]) > 1e-9:
        raise r.error("size", "equal x and y sizes (the diameter) for a cylinder", size.tolist())
    if min(size[0], size[1]) > 0.08:
        raise r.error("size", "a footprint that fits the 0.085 m gripper (<= 0.08 m on one side)", size.tolist())
    grasp = _positive(r, "grasp_height", default=float(size[2]) / 2.0)
    if grasp > size[2]:
        raise r.error("grasp_height", f"at most the object's height {size[2]}", grasp)
    obj = SceneObject(
        name=r.string("name"),
        kind=kind,
        size=size,
        mass=_positive(r, "mass"),
        colour=_colour(r),
        position=_vector(r, "position", 2),
        yaw=r.number("yaw", default=0.0),
        friction=_positive(r, "friction", default=0.7),
        present=r.boolean("present", default=True),
        grasp_height=grasp,
    )
    r.done()
    return obj


def _fixture(r: ConfigTable) -> Fixture:
    fixture = Fixture(
        name=r.string("name"),
        kind=r.string("kind", choices=FIXTURE_KINDS),
        size=_vector(r, "size", 3, positive=True),
        position=_vector(r, "position", 2),
        colour=_colour(r),
    )
    r.done()
    return fixture


def _unique(file: str, key: str, names: list[str]) -> None:
    seen: set[str] = set()
    for n in names:
        if n in seen:
            raise ConfigError(file, key, "unique names", n)
        seen.add(n)


def _inside(r: ConfigTable, name: str, point: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    n = len(point)
    if np.any(point < lo[:n]) or np.any(point > hi[:n]):
        raise r.error(name, f"a point inside the workspace {lo.tolist()}..{hi.tolist()}", point.tolist())


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file. Raises ConfigError(file, key, expected, got) on any mistake."""
    file = str(path)
    return load_scene_text(read_toml(Path(path), file, "scene"), file)


def load_scene_text(text: str, source: str | Path) -> Scene:
    """Validate a scene from its text (the copy frozen with a study's protocol); ``source`` names it in errors.
    Raises ConfigError(file, key, expected, got) on any mistake."""
    file = str(source)
    # Each table has its own reader; the order they run in decides which of two mistakes is reported.
    top = ConfigTable(file, parse_toml(text, file))
    ws_min, ws_max = _workspace(top.table("workspace"))
    table = _table(top.table("table"))
    sensing_q, sensing = _sensing_pose(top.table("sensing_pose"), ws_min, ws_max)
    lift_m = None if top.raw("placement_lift_m", None) is None else _positive(top, "placement_lift_m")
    objects = _objects(top, ws_min, ws_max)
    fixtures = tuple(_fixture(r) for r in top.tables("fixtures"))
    _unique(file, "fixtures", [f.name for f in fixtures])
    placements = _placements(top, {f.name for f in fixtures}, ws_min, ws_max)
    object_names = {o.name for o in objects}
    oracle = _oracle(top.table("oracle"))
    has_placing = top.boolean("has_placing")
    targets = _targets(top, object_names, {p.name for p in placements}, has_placing)
    events = _roommate(top, objects, ws_min, ws_max)
    success = _success(top.table("success"), object_names, len(placements), has_placing)
    crop_min, crop_max = _perception_crop(top.table("perception", required=False), ws_min, ws_max)
    scene = Scene(
        name=top.string("name"),
        description=top.text("description"),
        practice=top.boolean("practice", default=False),
        has_placing=has_placing,
        time_limit_s=_positive(top, "time_limit_s", default=DEFAULT_TIME_LIMIT_S),
        sensing_pose=sensing,
        sensing_joints=sensing_q,
        workspace_min=ws_min,
        workspace_max=ws_max,
        table=table,
        objects=objects,
        fixtures=fixtures,
        placements=placements,
        oracle=oracle,
        targets=targets,
        roommate=events,
        success=success,
        perception_crop_min=crop_min,
        perception_crop_max=crop_max,
        source=file,
        placement_lift_m=lift_m,
    )
    top.done()
    check_geometry(scene)
    _check_reach(scene)
    return scene


def _workspace(ws: ConfigTable) -> tuple[np.ndarray, np.ndarray]:
    """The ``[workspace]`` table: its (3,) min and max corners in metres, base frame."""
    ws_min, ws_max = _vector(ws, "min", 3), _vector(ws, "max", 3)
    if np.any(ws_min >= ws_max):
        raise ws.error("max", "each coordinate greater than workspace.min", ws_max.tolist())
    ws.done()
    return ws_min, ws_max


def _table(tr: ConfigTable) -> Table:
    """The ``[table]`` table: its top's height, size and centre (m), and colour."""
    table = Table(
        height=tr.number("height", default=0.0),
        size=_vector(tr, "size", 2, positive=True),
        centre=_vector(tr, "centre", 2),
        colour=_vector(tr, "colour", 3, default=(0.82, 0.78, 0.7)),
    )
    tr.done()
    return table


def _sensing_pose(sp: ConfigTable, ws_min: np.ndarray, ws_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ``[sensing_pose]`` table: the (7,) joint angles (rad, wrapped; read in degrees) within the joint
    limits, and the (3,) TCP position there (m, base frame), inside the workspace."""
    sensing_q = gen3.wrap_joint_angles(_vector(sp, "joints_deg", 7))
    if np.any(sensing_q < gen3.GEN3_LOWER) or np.any(sensing_q > gen3.GEN3_UPPER):
        limits = ", ".join(f"{math.degrees(v):.1f}" for v in gen3.GEN3_UPPER[np.isfinite(gen3.GEN3_UPPER)])
        raise sp.error("joints_deg", f"angles within the joint limits (joints 2, 4, 6: +- {limits} deg)",
                       sp.raw("joints_deg"))
    sensing = gen3.gen3_forward_kinematics(sensing_q, gen3.tcp_from_flange())[:3, 3]
    _inside(sp, "joints_deg", sensing, ws_min, ws_max)
    sp.done()
    return sensing_q, sensing


def _objects(top: ConfigTable, ws_min: np.ndarray, ws_max: np.ndarray) -> tuple[SceneObject, ...]:
    """The ``[[objects]]`` tables: at least one, uniquely named, each standing inside the workspace."""
    object_tables = top.tables("objects", required=True)
    objects = tuple(_object(r) for r in object_tables)
    if not objects:
        raise top.error("objects", "at least one object")
    _unique(top.file, "objects", [o.name for o in objects])
    for r, o in zip(object_tables, objects, strict=True):
        _inside(r, "position", o.position, ws_min, ws_max)
    return objects


def _placements(top: ConfigTable, fixture_names: set[str], ws_min: np.ndarray,
                ws_max: np.ndarray) -> tuple[Placement, ...]:
    """The ``[[placements]]`` tables: uniquely named, each on a fixture of the scene, inside the workspace."""
    placements = []
    for r in top.tables("placements"):
        fx = r.name_of("fixture", fixture_names, "a fixture")
        pos = _vector(r, "position", 3)
        _inside(r, "position", pos, ws_min, ws_max)
        placements.append(Placement(r.string("name"), fx, pos, _positive(r, "radius", default=0.05)))
        r.done()
    _unique(top.file, "placements", [p.name for p in placements])
    return tuple(placements)


def _oracle(orr: ConfigTable) -> Oracle:
    """The ``[oracle]`` table: what SAG is told (its kind and (K, 3) goal positions in metres)."""
    oracle = Oracle(
        orr.string("kind", choices=ORACLE_KINDS),
        np.array(orr.points("positions", 3), dtype=float).reshape(-1, 3),
    )
    orr.done()
    return oracle


def _targets(top: ConfigTable, object_names: set[str], placement_names: set[str],
             has_placing: bool) -> tuple[Target, ...]:
    """The ``[[targets]]`` tables: at least one; each names an object and, with placing, a placement."""
    targets = []
    for r in top.tables("targets", required=True):
        obj = r.name_of("object", object_names, "an object")
        pl = r.name_of("placement", placement_names, "a placement", default="")
        if has_placing and not pl:
            raise r.error("placement", "a placement name (has_placing is true)")
        targets.append(Target(obj, pl))
        r.done()
    if not targets:
        raise top.error("targets", "at least one target")
    return tuple(targets)


def _roommate(top: ConfigTable, objects: Sequence[SceneObject], ws_min: np.ndarray,
              ws_max: np.ndarray) -> tuple[RoommateEvent, ...]:
    """The ``[[roommate]]`` tables, in time order: exactly one appear event for each object not present at
    the start, none for the others."""
    object_names = {o.name for o in objects}
    events = []
    for r in top.tables("roommate"):
        obj = r.name_of("object", object_names, "an object")
        pos = _vector(r, "position", 2)
        _inside(r, "position", pos, ws_min, ws_max)
        action = r.string("action", choices=ROOMMATE_ACTIONS)
        events.append(RoommateEvent(r.number("time_s", low=0.0), action, obj, pos))
        r.done()
    events.sort(key=lambda e: e.time_s)
    for o in objects:
        appears = [e for e in events if e.object == o.name and e.action == "appear"]
        if not o.present and len(appears) != 1:
            raise ConfigError(top.file, "roommate",
                              f"exactly one appear event for object {o.name!r} (present = false)")
        if o.present and appears:
            raise ConfigError(top.file, "roommate",
                              f"no appear event for {o.name!r}, which is present from the start")
    return tuple(events)


def _success(sr: ConfigTable, object_names: set[str], n_placements: int, has_placing: bool) -> SuccessRule:
    """The ``[success]`` table: the rule, the objects it names, and the lift (m) of grasp_and_lift."""
    rule = sr.string("rule", choices=SUCCESS_RULES)
    if rule == "grasp_and_lift":
        names: tuple[str, ...] = (sr.string("object"),)
        sr.refuse("objects", 'no objects list for rule = "grasp_and_lift" (it names one object)')
    else:
        listed = sr.string_list("objects", expected="a non-empty list of object names")
        if not listed:
            raise sr.error("objects", "a non-empty list of object names", list(listed or ()))
        names = listed
        if len(names) > n_placements:
            raise sr.error("objects", f"no more objects than placements ({n_placements})", list(names))
        sr.refuse("object", f'no object for rule = "{rule}" (it names a list of objects)')
    for n in names:
        if n not in object_names:
            raise sr.error("objects" if rule != "grasp_and_lift" else "object", "names of objects in this scene", n)
    success = SuccessRule(rule, names, _positive(sr, "lift_m", default=0.05))
    if rule != "grasp_and_lift" and not has_placing:
        raise sr.error("rule", "grasp_and_lift when has_placing is false", rule)
    sr.done()
    return success


def _perception_crop(pr: ConfigTable, ws_min: np.ndarray, ws_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The optional ``[perception]`` table: VOSA's (3,) crop corners in metres (default: the workspace)."""
    crop_min = _vector(pr, "crop_min", 3, default=tuple(ws_min.tolist()))
    crop_max = _vector(pr, "crop_max", 3, default=tuple(ws_max.tolist()))
    if np.any(crop_min >= crop_max):
        raise pr.error("crop_max", "each coordinate greater than perception.crop_min", crop_max.tolist())
    pr.done()
    return crop_min, crop_max


class OutOfReachError(ConfigError):
    """A point a scene names (grasp point, SAG goal, placement goal) that the level gripper cannot reach."""

    def __init__(self, file: str, key: str, what: str, point: np.ndarray, shortfall_m: float) -> None:
        where = ", ".join(f"{v:.3f}" for v in point)
        UserError.__init__(
            self,
            f"{file}: {key}: {what} at ({where}) m is {shortfall_m:.2f} m out of reach of the gripper held level "
            "(Gen3 inverse kinematics from the sensing pose, within the joint limits)",
        )
        self.file, self.key, self.expected, self.got = file, key, "a reachable point", point.tolist()


@functools.lru_cache(maxsize=4096)
def _shortfall(point: tuple[float, float, float], sensing_q: tuple[float, ...]) -> float:
    return gen3.gen3_reach_shortfall(np.array(point), q0=np.array(sensing_q))


def reach_points(scene: Scene) -> list[tuple[str, str, np.ndarray]]:
    """Every TCP point the task needs, as (dotted key, what, (3,) m): each object's grasp point where it starts
    and wherever the roommate puts it, SAG's oracle goals, and each placement goal, both as written and, with
    ``placement_lift_m``, at the height the rule gives for each object that is placed there."""
    th = scene.table.height
    points = []
    for i, o in enumerate(scene.objects):
        points.append((f"objects[{i}].position", f"the grasp point of {o.name}", o.grasp_point(th)))
        for k, ev in enumerate(scene.roommate):
            if ev.object == o.name:
                grasp = o.grasp_point(th, ev.position)
                points.append((f"roommate[{k}].position", f"the grasp point of {o.name}", grasp))
    for i, g in enumerate(scene.oracle_goals):
        points.append((f"oracle.positions[{i}]", "SAG's goal", g))
    for i, pl in enumerate(scene.placements):
        points.append((f"placements[{i}].position", f"placement {pl.name}", pl.position))
        if scene.placement_lift_m is not None:
            for t in scene.targets:
                if t.placement == pl.name:
                    z = th + scene.object(t.object).grasp_height + scene.placement_lift_m
                    lifted = np.array([pl.position[0], pl.position[1], z])
                    points.append((f"placements[{i}].position", f"placement {pl.name} (lifted for {t.object})", lifted))
    return points


def _check_reach(scene: Scene) -> None:
    q = tuple(float(v) for v in scene.sensing_joints)
    for key, what, point in reach_points(scene):
        short = _shortfall(tuple(round(float(v), 6) for v in point), q)
        if short > 0.0:
            short = max(short, 0.001)
            raise OutOfReachError(scene.source or scene.name, key, what, point, short)


SCENES_DIR = Path(__file__).resolve().parent.parent / "protocols" / "scenes"


def scene_path(name: str) -> Path:
    """The shipped scene file for ``name`` (``protocols/scenes/<name>.toml``)."""
    return SCENES_DIR / f"{name}.toml"


def available_scenes() -> list[str]:
    """Names of the scene files shipped in ``protocols/scenes/``."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def scene_perception_config(scene: Scene, base: PerceptionConfig | None = None) -> PerceptionConfig:
    """A ``vosa.perception.PerceptionConfig`` for ``scene``: its perception crop and table height.

    base: a PerceptionConfig whose other settings are kept (default: the defaults).
    """
    import dataclasses

    from vosa.perception import PerceptionConfig as _Config

    cfg = _Config() if base is None else base
    return dataclasses.replace(
        cfg,
        workspace_min=_point(scene.perception_crop_min),
        workspace_max=_point(scene.perception_crop_max),
        table_height_m=float(scene.table.height),
    )


def _point(v: np.ndarray) -> tuple[float, float, float]:
    """A 3-vector (m) as the plain floats a PerceptionConfig holds."""
    x, y, z = (float(c) for c in v)
    return (x, y, z)

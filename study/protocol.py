"""The study protocol: one TOML file, validated once on load into frozen dataclasses.

``load_protocol(path) -> Protocol`` reads the file with ``study.config_file`` (the reader scenes use too) and
checks every key: a wrong type, a value out of range, a missing required key, an unknown key (typos must not
pass silently) or a scene file that does not exist raises ``study.errors.ConfigError(file, dotted_key,
expected, got)``, one line.

Layout (``protocols/paper.toml`` is the full example; task, treatment and practice tables keep file order)::

    study_id = "vosapaper"            # letters and digits: it names data/<study_id>.db and the export files
    title = "..."
    planned_n = 18
    control_rate_hz = 10              # Hz, the control loop (30 also runs)
    speed_m_s = 0.05                  # m/s, end-effector speed at full command
    perception_rate_hz = 2            # Hz, VOSA's clustering rate (<= control_rate_hz)
    [camera]      width = 320, height = 240          # pixels, the simulated wrist camera
    [viewer]      eye, target (m, base frame), fov_deg, width, height, fullscreen, display, inset
                  ("top" | "side" | "none"), depth_cues: the participant's window (a third-person view of the
                  simulation, a second view at right angles, and the heads-up display)
    [assistance]  w1, w2, alpha_function, alpha_<parameter> for each parameter of that function (piecewise,
                  linear: alpha_low, alpha_high; sigmoid: alpha_midpoint, alpha_steepness), alpha_max,
                  idle_takeover, normalise_input, confidence_max, sensing_radius_m; the names, defaults and
                  ranges of the alpha functions are ``vosa.arbitration.ALPHA_FUNCTIONS``
    [counter]     kind = "geometric" | "yolo" (+ weights = "path/to/yolov5s.onnx"); "oracle" is refused
    [perception]  intent_offset_m = [x, y, z]        # metres, added to every perceived centroid (VOSA's goals)
    [treatments.<name>]  kind = "teleop" | "sag" | "vosa", auto_return = bool (default: assisted true,
                         teleop false: the arm returns to the sensing pose on Y)
    [tasks.<name>]       scene = "scenes/<name>.toml" (relative to this file), time_limit_s, max_attempts,
                         instructions (optional)
    [practice.<name>]    scene, treatment, time_limit_s, max_attempts, instructions; run in file order
    [design]             kind = "williams" | "latin" | "random" (+ seed) | "fixed" (+ order = [names])
    [questionnaire]      scale_min = 1, scale_max = 7
    [questionnaire.items.<id>]  text, anchors = [low, high] (or one per scale point), better = higher|lower,
                         label (optional: Table I's column title); adding an item here is all it takes: the
                         survey asks it, simulated participants answer it, the export and the analysis carry it
    [preference]         text, options = ["I", "II", "III", "none"], comment = true

The protocol hash (``Protocol.hash``, sha256 hex) covers the protocol file's bytes and every file it names
(scenes, YOLO weights), so a study database can refuse a protocol that changed after enrollment.
Scenes are parsed by ``study.scenes.load_scene`` on demand (``Task.load_scene()``), not here.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from study.config_file import ConfigTable, parse_toml, read_toml
from study.design import DESIGN_KINDS, ROMAN, DesignSpec, design_rows
from study.errors import ConfigError
from study.protocol_checks import check_protocol
from vosa.arbitration import ALPHA_FUNCTIONS, ALPHA_MAX, DEFAULT_ALPHA_FUNCTION, default_alpha_params
from vosa.assistance import TREATMENTS, AssistanceConfig

if TYPE_CHECKING:
    from study.scenes import Scene
    from vosa.perception import PerceptionConfig

TREATMENT_KINDS: tuple[str, ...] = TREATMENTS  # the assistance kinds vosa.assistance.make_policy builds
COUNTER_KINDS: tuple[str, ...] = ("geometric", "yolo")
_STUDY_ID = re.compile(r"[A-Za-z0-9]{1,40}")


@dataclass(frozen=True)
class ProtocolFile:
    """A file the protocol consists of: role ("protocol", "scene", "weights"), its path relative to the
    protocol file's folder (as written in the protocol; the protocol itself by its file name), the
    resolved absolute path, and the sha256 hex digest of its bytes."""

    role: str
    relpath: str
    path: Path
    sha256: str
    # The text as it was hashed (protocol and scene files; None for weights): what a session uses, so a file
    # edited on disk after the hash was taken is never read.
    text: str | None = dataclasses.field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Camera:
    """The wrist camera's image size in pixels (the simulation renders at this size)."""

    width: int = 320
    height: int = 240


VIEWER_INSETS = ("top", "side", "none")  # the second view's kinds: study.screen.view.INSETS and none


@dataclass(frozen=True)
class Viewer:
    """The participant's window: a third-person camera on the table and the window it is shown in.

    eye, target: where the main view's camera is and what it looks at (m, base frame: x forward from the arm's
    base, y left, z up, table top at z = 0); the image's up is the world's +z. The default is a person
    standing behind the arm's base and a little to its left (the objects' side), eyes about 1 m above the
    table, looking down the table the way the gripper points: the stick forward (+x) moves the gripper up
    the screen and into it, left moves it left; it frames the arm, the objects and the fixtures (x -0.1 to
    1.0 m, y -0.4 to 0.6 m, z 0 to 0.4 m). fov_deg: its vertical field of view in degrees. width, height: the
    window in pixels. fullscreen: fill the monitor ``display`` (0 the first; a lab shows the participant's
    window full screen on a second monitor) at its own resolution, width and height unused. inset: the second
    view, at right angles to the main one, beside it (``study.screen.view.INSETS``): "top" (from above,
    forward up the image), "side" (from the arm's left) or "none". depth_cues: the drop line from the gripper
    to the surface below it, with a spot where it lands (``study.screen.cues``).
    """

    eye: tuple[float, float, float] = (-0.35, 0.70, 1.05)
    target: tuple[float, float, float] = (0.62, 0.12, 0.06)
    fov_deg: float = 46.0
    width: int = 960
    height: int = 640
    fullscreen: bool = False
    display: int = 0
    inset: str = "top"
    depth_cues: bool = True


@dataclass(frozen=True)
class AssistanceParams:
    """The protocol's ``[assistance]`` table: prediction (eq. 2) and arbitration (eq. 3) parameters shared by
    every assisted treatment; the defaults are ``vosa``'s (the authors').

    w1, w2: confidence weights (eq. 2). alpha_function: a name of ``vosa.arbitration.ALPHA_FUNCTIONS``;
    alpha_params: that function's parameters, all of them (piecewise / linear: low, high; sigmoid: midpoint,
    steepness), dimensionless confidences. alpha_max: cap of alpha in (0, 1]. idle_takeover: the robot drives
    alone when the stick is released and c > 0.4. normalise_input: the stick vector is scaled to unit length
    (the gamepad's setting, not the assistance's). confidence_max: the upper clip of c (1; the authors used 0.8
    in deceptive grasping). sensing_radius_m: VOSA updates its intents only within this distance (m) of the
    sensing pose (None: wherever the camera can see; the authors stopped updating once the end effector's x
    passed 0.45 m).
    """

    w1: float = AssistanceConfig.w1
    w2: float = AssistanceConfig.w2
    alpha_function: str = DEFAULT_ALPHA_FUNCTION
    alpha_params: Mapping[str, float] = dataclasses.field(default_factory=default_alpha_params)
    alpha_max: float = ALPHA_MAX
    idle_takeover: bool = AssistanceConfig.idle_takeover
    normalise_input: bool = True
    confidence_max: float = AssistanceConfig.confidence_clip[1]
    sensing_radius_m: float | None = AssistanceConfig.sensing_radius_m


@dataclass(frozen=True)
class PerceptionParams:
    """VOSA's perception settings that belong to the study rather than to a scene (a scene sets its crop).

    intent_offset_m: (x, y, z) metres, base frame, added to every perceived cluster centroid to make VOSA's
    goals. A camera sees only the faces turned to it: from the authors' sensing pose (the tool level, looking
    along +x) a centroid lies on the objects' front faces, about half an object's depth short of its centre
    in x. The authors added (0.025, -0.01, 0); the default adds nothing.
    """

    intent_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class CounterConfig:
    """The VOSA object counter: "geometric" (no model) or "yolo" with a local weights file (.pt / .onnx)."""

    kind: str = "geometric"
    weights: Path | None = None


@dataclass(frozen=True)
class Treatment:
    """One treatment: its name (never shown to the participant), kind, and whether the arm returns to the
    sensing pose by itself after a release (True) or on the Y button (False)."""

    name: str
    kind: str
    auto_return: bool


@dataclass(frozen=True)
class Task:
    """A study task: name, scene file (absolute ``scene_path``; ``scene`` as written), time limit in seconds,
    the most attempts per treatment, and optional instructions the experimenter reads out."""

    name: str
    scene: str
    scene_path: Path
    time_limit_s: float
    max_attempts: int
    instructions: str = ""

    def load_scene(self) -> Scene:
        """Parse this task's scene with ``study.scenes.load_scene`` (a ConfigError if the scene is wrong)."""
        # Imported here: scenes check reach with the Gen3 kinematics (study.worlds), which the analysis, a
        # reader of protocols, must not load.
        from study.scenes import load_scene

        return load_scene(self.scene_path)


@dataclass(frozen=True, kw_only=True)
class PracticeTask(Task):
    """A familiarisation task, run before the study tasks in protocol order, under ``treatment``."""

    treatment: str


@dataclass(frozen=True)
class LikertItem:
    """One questionnaire item, the single description of it every part of the project uses (the survey, the
    simulated participants, the export and the analysis).

    id: the name in the data (``measure`` in the export). text: the question as the participant reads it.
    anchors: the words of the scale's two ends, or one per scale point. higher_is_better: False for an item
    such as frustration, where a lower answer is the better experience (the analysis's direction, Table I's
    arrow and best mark). label: the short title of Table I's column and of figures ("Help", "Future
    Collab."); the protocol's ``label`` key, or the id with its first letter capitalised and _ as spaces.
    """

    id: str
    text: str
    anchors: tuple[str, ...]
    higher_is_better: bool
    label: str = ""

    def __post_init__(self) -> None:
        if not self.label:
            object.__setattr__(self, "label", default_label(self.id))

    @property
    def low_anchor(self) -> str:
        """The words of the scale's lowest point."""
        return self.anchors[0] if self.anchors else ""

    @property
    def high_anchor(self) -> str:
        """The words of the scale's highest point."""
        return self.anchors[-1] if self.anchors else ""


def default_label(item_id: str) -> str:
    """An item's label when the protocol gives none: ``future_collab`` -> ``Future collab``."""
    words = item_id.replace("_", " ").strip()
    return words[:1].upper() + words[1:]


@dataclass(frozen=True)
class Questionnaire:
    """The Likert questionnaire asked after every treatment: its items in the order they are asked, and the
    scale every item is answered on (whole numbers from scale_min to scale_max)."""

    items: tuple[LikertItem, ...]
    scale_min: int = 1
    scale_max: int = 7

    def item(self, item_id: str) -> LikertItem:
        """The item with id ``item_id``; KeyError when the questionnaire has none."""
        for it in self.items:
            if it.id == item_id:
                return it
        raise KeyError(item_id)

    @property
    def item_ids(self) -> tuple[str, ...]:
        """The items' ids, in the order they are asked."""
        return tuple(it.id for it in self.items)

    def on_scale(self, value: int) -> bool:
        """True for an answer this questionnaire accepts (a whole number within the scale)."""
        return self.scale_min <= value <= self.scale_max


@dataclass(frozen=True)
class PreferenceQuestion:
    """The question after each task: options are the blinded labels ("I", "II", ...) plus "none"."""

    text: str
    options: tuple[str, ...]
    comment: bool = True


@dataclass(frozen=True)
class Protocol:
    """A validated study protocol. Units: Hz, m/s, seconds, pixels.

    path: the protocol file (absolute). text: its contents. files: the protocol file first, then every file it
    names. hash: sha256 hex over all of ``files`` (see ``protocol_hash``).
    """

    path: Path
    text: str
    study_id: str
    title: str
    planned_n: int
    control_rate_hz: float
    speed_m_s: float
    perception_rate_hz: float
    camera: Camera
    viewer: Viewer
    assistance: AssistanceParams
    perception: PerceptionParams
    counter: CounterConfig
    treatments: tuple[Treatment, ...]
    tasks: tuple[Task, ...]
    practice: tuple[PracticeTask, ...]
    design: DesignSpec
    questionnaire: Questionnaire
    preference: PreferenceQuestion
    files: tuple[ProtocolFile, ...]
    hash: str

    @property
    def treatment_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.treatments)

    @property
    def task_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.tasks)

    @property
    def camera_resolution(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return (self.camera.width, self.camera.height)

    def treatment(self, name: str) -> Treatment:
        for t in self.treatments:
            if t.name == name:
                return t
        raise KeyError(name)

    def task(self, name: str) -> Task:
        for t in self.tasks:
            if t.name == name:
                return t
        raise KeyError(name)

    def design_rows(self) -> tuple[tuple[str, ...], ...]:
        """The counterbalancing design's rows (treatment orders); empty for a random design."""
        return design_rows(self.design, self.treatment_names)

    def step_keys(self, allocation: Mapping[str, Sequence[str]]) -> list[str]:
        """Every step of a session for a participant with ``allocation``, in the order the runner takes them.

        ``practice/<i>`` (1-based) per practice task; then per task, per treatment in the participant's order:
        ``task/<task>/<treatment>/attempt`` (the attempts are over) and ``task/<task>/<treatment>/questionnaire``;
        then ``task/<task>/preference``. The runner records these with ``StudyStore.record_step_done`` and
        resumes at the first one not done; ``vosa-study status`` counts them.
        """
        keys = [f"practice/{i}" for i in range(1, len(self.practice) + 1)]
        for task in self.tasks:
            for treatment in allocation[task.name]:
                keys.append(f"task/{task.name}/{treatment}/attempt")
                keys.append(f"task/{task.name}/{treatment}/questionnaire")
            keys.append(f"task/{task.name}/preference")
        return keys

    def scene_for(self, task: Task) -> Scene:
        """The task's (or practice task's) scene parsed from the text frozen with this protocol (hashed at load,
        or stored in the study database), never from the file on disk now: a scene edited during a session is
        not used. ConfigError if the text no longer matches its hash or the scene is wrong."""
        entry = next((f for f in self.files if f.role == "scene" and f.relpath == task.scene), None)
        if entry is None or entry.text is None:
            raise ConfigError(_display(self.path), f"tasks.{task.name}.scene", "a scene stored with the protocol",
                              task.scene)
        if sha256_hex(entry.text.encode("utf-8")) != entry.sha256:
            raise ConfigError(_display(entry.path), "(file)", "the scene as hashed when the study was created",
                              "a different text")
        from study.scenes import load_scene_text  # here, not above: see Task.load_scene

        return load_scene_text(entry.text, entry.path)

    def load_scenes(self) -> dict[str, Scene]:
        """Parse every scene (tasks and practice) with ``study.scenes.load_scene``; {relative path: Scene}.

        Raises ConfigError for a bad scene.
        """
        out: dict[str, Scene] = {}
        for t in (*self.tasks, *self.practice):
            if t.scene not in out:
                out[t.scene] = t.load_scene()
        return out

    def assistance_config(self, treatment: str | None = None) -> AssistanceConfig:
        """The assistance's ``vosa.assistance.AssistanceConfig`` from this protocol's parameters.

        Return to the sensing pose: ``auto_return`` comes from the assisted treatments and
        ``teleop_auto_return`` from the teleop ones; with ``treatment`` given, that treatment's own setting
        overrides the one of its kind. ``normalise_input`` is the gamepad's, not the assistance's.
        """
        a = self.assistance
        assisted = [t for t in self.treatments if t.kind != "teleop"]
        teleop = [t for t in self.treatments if t.kind == "teleop"]
        auto_return = assisted[0].auto_return if assisted else AssistanceConfig.auto_return
        teleop_auto_return = teleop[0].auto_return if teleop else AssistanceConfig.teleop_auto_return
        if treatment is not None:
            t = self.treatment(treatment)
            if t.kind == "teleop":
                teleop_auto_return = t.auto_return
            else:
                auto_return = t.auto_return
        return AssistanceConfig(
            speed_m_s=self.speed_m_s,
            w1=a.w1,
            w2=a.w2,
            alpha_function=a.alpha_function,
            alpha_params=dict(a.alpha_params),
            alpha_max=a.alpha_max,
            idle_takeover=a.idle_takeover,
            auto_return=auto_return,
            teleop_auto_return=teleop_auto_return,
            perception_rate_hz=self.perception_rate_hz,
            confidence_clip=(0.0, a.confidence_max),
            sensing_radius_m=a.sensing_radius_m,
        )

    def perception_config(self) -> PerceptionConfig:
        """``vosa.perception.PerceptionConfig`` with this protocol's perception settings (the intent offset); a
        scene's crop and table height go on top of it (``study.scenes.scene_perception_config(scene, base)``)."""
        # Imported here: vosa.perception loads scipy, which reading a protocol does not need.
        from vosa.perception import PerceptionConfig

        return PerceptionConfig(intent_offset_m=self.perception.intent_offset_m)


def sha256_hex(data: bytes) -> str:
    """The sha256 hex digest of ``data``."""
    return hashlib.sha256(data).hexdigest()


def protocol_hash(files: Iterable[ProtocolFile]) -> str:
    """sha256 hex over the files' roles, relative paths and digests, in order (protocol file first).

    The protocol file enters by its contents only, so renaming or moving it (with its scenes) keeps the hash.
    """
    h = hashlib.sha256()
    for f in files:
        rel = "" if f.role == "protocol" else f.relpath
        h.update(f"{f.role}\0{rel}\0{f.sha256}\n".encode())
    return h.hexdigest()


def _file_entry(role: str, relpath: str, base: Path) -> ProtocolFile:
    """The file's digest and, for a scene, its text, from one read (what is hashed is what is used)."""
    path = (base / relpath).resolve()
    data = path.read_bytes()
    text = None
    if role == "scene":
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ConfigError(_display(path), "(file)", "UTF-8 text",
                              f"undecodable byte at offset {exc.start}") from None
    return ProtocolFile(role=role, relpath=relpath, path=path, sha256=sha256_hex(data), text=text)


def _existing_file(table: ConfigTable, name: str, base: Path, check: bool, expected: str) -> tuple[str, Path]:
    rel = table.string(name, expected=expected)
    try:
        path = (base / rel).resolve()
        if check and not path.is_file():
            raise table.error(name, f"{expected}; no file at {path}", rel)
        if check:
            path.open("rb").close()
    except (OSError, ValueError, RuntimeError) as exc:  # NUL byte, link loop, unreadable
        raise table.error(name, f"{expected} at a usable path", f"{rel} ({exc})") from None
    return rel, path


def _viewer(table: ConfigTable) -> Viewer:
    """The ``[viewer]`` table (every key optional; defaults: ``Viewer()``)."""
    default = Viewer()

    def point(name: str, fallback: tuple[float, float, float]) -> tuple[float, float, float]:
        x, y, z = table.numbers(name, 3, fallback, expected="a list of 3 numbers (x, y, z in metres, base frame)")
        return (x, y, z)

    eye = point("eye", default.eye)
    target = point("target", default.target)
    if math.dist(eye, target) < 0.05:
        raise table.error("target", "a point at least 0.05 m from eye", list(target))
    if math.hypot(target[0] - eye[0], target[1] - eye[1]) < 1e-3:
        # Looking straight up or down leaves the image's up (the world's +z) undefined.
        raise table.error("target", "a point not straight above or below eye", list(target))
    viewer = Viewer(
        eye=eye,
        target=target,
        fov_deg=table.number("fov_deg", default.fov_deg, 10, 120),
        width=table.integer("width", default.width, 160, 7680),
        height=table.integer("height", default.height, 120, 4320),
        fullscreen=table.boolean("fullscreen", default.fullscreen),
        display=table.integer("display", default.display, 0, 16),
        inset=table.string("inset", default.inset, choices=VIEWER_INSETS),
        depth_cues=table.boolean("depth_cues", default.depth_cues),
    )
    table.done()
    return viewer


def _assistance(asst: ConfigTable) -> AssistanceParams:
    """The ``[assistance]`` table: exactly the keys of ``AssistanceParams`` (the alpha function's parameters
    as ``alpha_<name>``, with the names, defaults and ranges ``vosa.arbitration.ALPHA_FUNCTIONS`` declares)."""
    default = AssistanceParams()
    alpha_function = asst.string("alpha_function", default.alpha_function, choices=tuple(ALPHA_FUNCTIONS))
    spec = ALPHA_FUNCTIONS[alpha_function]
    alpha_params = {p.name: asst.number(f"alpha_{p.name}", p.default, p.low, p.high, p.low_open)
                    for p in spec.parameters}
    if spec.ordered is not None:
        first, second = spec.ordered
        if not alpha_params[first] < alpha_params[second]:
            # Either may be the mistake: both are named, each with where its value came from.
            def stated(name: str) -> str:
                default = "" if asst.raw(f"alpha_{name}", None) is not None else " (the default)"
                return f"alpha_{name} = {alpha_params[name]:g}{default}"

            key = second if asst.raw(f"alpha_{second}", None) is not None else first
            raise asst.error(f"alpha_{key}", f"alpha_{second} > alpha_{first}", f"{stated(first)}, {stated(second)}")
    own = ", ".join(f"alpha_{name}" for name in spec.parameter_names)
    for other in ALPHA_FUNCTIONS.values():
        for p in other.parameters:
            if p.name not in spec.parameter_names:
                asst.refuse(f"alpha_{p.name}", f'no alpha_{p.name} for alpha_function = "{alpha_function}" (its '
                                               f"parameters: {own})")
    params = AssistanceParams(
        w1=asst.number("w1", default.w1, 0),
        w2=asst.number("w2", default.w2, 0),
        alpha_function=alpha_function,
        alpha_params=alpha_params,
        alpha_max=asst.number("alpha_max", default.alpha_max, 0, 1, low_open=True),
        idle_takeover=asst.boolean("idle_takeover", default.idle_takeover),
        normalise_input=asst.boolean("normalise_input", default.normalise_input),
        confidence_max=asst.number("confidence_max", default.confidence_max, 0, 1, low_open=True),
        sensing_radius_m=(asst.number("sensing_radius_m", low=0, low_open=True)
                          if asst.raw("sensing_radius_m", None) is not None else default.sensing_radius_m),
    )
    # The keys the accessors asked for are AssistanceParams' own: anything else is refused with their names.
    asst.done()
    return params


def _hashed_files(text: str, path: Path, named: Sequence[tuple[str, str]]) -> tuple[ProtocolFile, ...]:
    """The protocol file (``text``, at ``path``) then each file it names ((role, path relative to its folder),
    the first time it is named), each hashed from one read."""
    entries = [ProtocolFile("protocol", path.name, path, sha256_hex(text.encode("utf-8")), text=text)]
    seen = set()
    for role, rel in named:
        if rel not in seen:
            seen.add(rel)
            entries.append(_file_entry(role, rel, path.parent))
    return tuple(entries)


def _camera(cam: ConfigTable) -> Camera:
    """The ``[camera]`` table: the wrist camera's width and height in pixels."""
    camera = Camera(width=cam.integer("width", Camera.width, 16, 4096),
                    height=cam.integer("height", Camera.height, 16, 4096))
    cam.done()
    return camera


def _perception(per: ConfigTable) -> PerceptionParams:
    """The ``[perception]`` table: the intent offset (m, base frame)."""
    offset = per.numbers("intent_offset_m", 3, PerceptionParams.intent_offset_m)
    if max(abs(v) for v in offset) > 0.2:
        # A centimetre-sized correction: more than 0.2 m is a unit mistake (mm) or a wrong frame.
        raise per.error("intent_offset_m", "a list of 3 numbers in metres, each within 0.2 of 0", list(offset))
    per.done()
    return PerceptionParams(intent_offset_m=offset)  # type: ignore[arg-type]


def _counter(ctr: ConfigTable, base: Path, check_files: bool) -> tuple[CounterConfig, str | None]:
    """The ``[counter]`` table, and the weights file as written (relative to the protocol; None unless YOLO)."""
    if ctr.raw("kind", None) == "oracle":
        raise ctr.error("kind", '"geometric" or "yolo" (the oracle counter is for tests and diagnostics, '
                                "never a real study)", "oracle")
    kind = ctr.string("kind", CounterConfig.kind, choices=COUNTER_KINDS)
    weights: Path | None = None
    rel: str | None = None
    if kind == "yolo":
        rel, weights = _existing_file(ctr, "weights", base, check_files,
                                      "a local YOLOv5 weights file (.pt or .onnx) relative to the protocol")
        if weights.suffix not in (".pt", ".onnx"):
            raise ctr.error("weights", "a .pt or .onnx file", rel)
    else:
        ctr.refuse("weights", 'no weights unless kind = "yolo"')
    ctr.done()
    return CounterConfig(kind=kind, weights=weights), rel


def _treatments(top: ConfigTable) -> tuple[Treatment, ...]:
    """The ``[treatments.<name>]`` tables, in file order (1 to as many as there are blinded labels)."""
    treatments = []
    for name, tt in top.named_tables("treatments"):
        kind = tt.string("kind", choices=TREATMENT_KINDS)
        treatments.append(Treatment(name=name, kind=kind, auto_return=tt.boolean("auto_return", kind != "teleop")))
        tt.done()
    if not 1 <= len(treatments) <= len(ROMAN):
        raise top.error("treatments", f"1 to {len(ROMAN)} treatments", len(treatments))
    return tuple(treatments)


def _tasks(top: ConfigTable, base: Path, check_files: bool) -> tuple[Task, ...]:
    """The ``[tasks.<name>]`` tables, in file order (at least one)."""
    tasks = []
    for name, tt in top.named_tables("tasks"):
        rel, scene_path = _existing_file(tt, "scene", base, check_files, "a scene file relative to the protocol")
        tasks.append(Task(
            name=name, scene=rel, scene_path=scene_path,
            time_limit_s=tt.number("time_limit_s", low=0, low_open=True),
            max_attempts=tt.integer("max_attempts", 3, 1, 100),
            instructions=tt.text("instructions"),
        ))
        tt.done()
    if not tasks:
        raise top.error("tasks", "at least one task")
    return tuple(tasks)


def _practice(top: ConfigTable, base: Path, check_files: bool, treatment_names: tuple[str, ...],
              task_names: set[str]) -> tuple[PracticeTask, ...]:
    """The optional ``[practice.<name>]`` tables, in file order; a name must differ from every task's."""
    practice = []
    for name, pt in top.named_tables("practice", required=False):
        rel, scene_path = _existing_file(pt, "scene", base, check_files, "a scene file relative to the protocol")
        treatment = pt.string("treatment", choices=treatment_names)
        practice.append(PracticeTask(
            name=name, scene=rel, scene_path=scene_path, treatment=treatment,
            time_limit_s=pt.number("time_limit_s", low=0, low_open=True),
            max_attempts=pt.integer("max_attempts", 3, 1, 100),
            instructions=pt.text("instructions"),
        ))
        pt.done()
    for p in practice:
        if p.name in task_names:
            raise ConfigError(top.file, f"practice.{p.name}", "a name different from every task's", p.name)
    return tuple(practice)


def _design(des: ConfigTable, treatment_names: tuple[str, ...]) -> DesignSpec:
    """The ``[design]`` table: the counterbalancing kind, with its seed (random) or order (fixed)."""
    kind = des.string("kind", DesignSpec.kind, choices=DESIGN_KINDS)
    seed = des.integer("seed", low=0) if kind == "random" else None
    order = None
    if kind == "fixed":
        order = des.string_list("order", expected=f"a list of the treatment names {list(treatment_names)}")
        if order is None or sorted(order) != sorted(treatment_names):
            raise des.error("order", f"each of the treatments {list(treatment_names)} once", list(order or ()))
    for key in ("seed", "order"):
        if key not in des.used:
            des.refuse(key, f"no {key} for a {kind} design")
    des.done()
    return DesignSpec(kind=kind, seed=seed, order=order)


def _preference(pref: ConfigTable, n_treatments: int) -> PreferenceQuestion:
    """The ``[preference]`` table: the question, its options (the blinded labels, then none) and the comment."""
    expected_options = (*ROMAN[:n_treatments], "none")
    options = pref.string_list("options", required=False) or expected_options
    if tuple(options) != expected_options:
        raise pref.error("options", f"{list(expected_options)} (one blinded label per treatment, then none)",
                         list(options))
    question = PreferenceQuestion(text=pref.string("text"), options=tuple(options),
                                  comment=pref.boolean("comment", True))
    pref.done()
    return question


def _questionnaire(q: ConfigTable) -> Questionnaire:
    """The ``[questionnaire]`` table: scale_min, scale_max and ``[questionnaire.items.<id>]`` (text, anchors,
    better, optional label), items in file order."""
    scale_min = q.integer("scale_min", 1, 0, 10)
    scale_max = q.integer("scale_max", 7, scale_min + 1, 100)
    points = scale_max - scale_min + 1
    items = []
    for item_id, it in q.named_tables("items"):
        anchors = it.string_list("anchors", expected=f"a list of 2 or {points} labels")
        if anchors is None or len(anchors) not in (2, points):
            raise it.error("anchors", f"a list of 2 or {points} labels", list(anchors or ()))
        better = it.string("better", choices=("higher", "lower"))
        label = it.text("label").strip()
        if len(label) > 40:
            raise it.error("label", "a short column title of at most 40 characters", label)
        items.append(LikertItem(id=item_id, text=it.string("text"), anchors=anchors,
                                higher_is_better=better == "higher", label=label))
        it.done()
    if not items:
        raise q.error("items", "at least one item")
    q.done()
    return Questionnaire(items=tuple(items), scale_min=scale_min, scale_max=scale_max)


def questionnaire_from_text(text: str, file: str) -> Questionnaire:
    """Only the ``[questionnaire]`` table of a protocol's TOML ``text`` (``file`` names it in errors), checked
    by the rules ``load_protocol`` applies to it: what the analysis reads from a study's stored protocol,
    without needing its scenes or the rest of the protocol to be valid under this version.
    ConfigError on a mistake in it."""
    return _questionnaire(ConfigTable(file, parse_toml(text, file)).table("questionnaire"))


def assistance_from_text(text: str, file: str) -> AssistanceParams:
    """Only the ``[assistance]`` table of a protocol's TOML ``text`` (its defaults when absent), by the rules
    ``load_protocol`` applies to it: the arbitration Fig. 3 draws, read as ``questionnaire_from_text`` reads
    the items. ConfigError on a mistake in it."""
    return _assistance(ConfigTable(file, parse_toml(text, file)).table("assistance", required=False))


def parse_protocol(text: str, path: Path | str, files: Sequence[ProtocolFile] | None = None) -> Protocol:
    """Validate protocol ``text`` as if read from ``path`` (scenes resolve relative to its folder).

    With ``files`` None the named files must exist and are hashed from disk (``load_protocol``); with
    ``files`` given (e.g. the copies a study database stored at init) they are taken as they are and nothing
    on disk is read or checked.
    """
    # Each table has its own reader; the order they run in decides which of two mistakes is reported.
    path = Path(path).resolve()
    file = _display(path)
    base = path.parent
    check_files = files is None
    top = ConfigTable(file, parse_toml(text, file))
    study_id = top.string(
        "study_id", pattern=_STUDY_ID,
        expected="letters and digits only, 1-40 characters (it names data/<study_id>.db and the export files)")
    title = top.string("title")
    planned_n = top.integer("planned_n", low=1)
    control_rate_hz = top.number("control_rate_hz", low=1, high=1000)
    speed_m_s = top.number("speed_m_s", low=0, high=0.5, low_open=True)
    perception_rate_hz = top.number("perception_rate_hz", default=2.0, low=0, low_open=True, high=control_rate_hz)
    camera = _camera(top.table("camera", required=False))
    viewer = _viewer(top.table("viewer", required=False))
    assistance = _assistance(top.table("assistance", required=False))
    perception = _perception(top.table("perception", required=False))
    counter, weights_file = _counter(top.table("counter", required=False), base, check_files)
    treatments = _treatments(top)
    treatment_names = tuple(t.name for t in treatments)
    tasks = _tasks(top, base, check_files)
    practice = _practice(top, base, check_files, treatment_names, {t.name for t in tasks})
    design = _design(top.table("design", required=False), treatment_names)
    questionnaire = _questionnaire(top.table("questionnaire"))
    preference = _preference(top.table("preference"), len(treatments))
    top.done()
    if files is None:
        named = [("scene", t.scene) for t in (*tasks, *practice)]
        if weights_file is not None:
            named.append(("weights", weights_file))
        files = _hashed_files(text, path, named)
    files = tuple(files)
    return Protocol(
        path=path, text=text, study_id=study_id, title=title, planned_n=planned_n, control_rate_hz=control_rate_hz,
        speed_m_s=speed_m_s, perception_rate_hz=perception_rate_hz, camera=camera, viewer=viewer,
        assistance=assistance, perception=perception, counter=counter, treatments=treatments, tasks=tasks,
        practice=practice, design=design, questionnaire=questionnaire, preference=preference, files=files,
        hash=protocol_hash(files),
    )


def load_protocol(path: Path | str) -> Protocol:
    """Read and validate the protocol at ``path`` (each key, then the whole: ``study.protocol_checks``);
    ConfigError (one line: file, key, expected) on any mistake."""
    path = Path(path)
    try:
        file = _display(path)
    except (OSError, ValueError, RuntimeError) as exc:  # a NUL byte, a symbolic link loop, a path too long
        raise ConfigError(repr(str(path)), "(file)", "a usable path to a protocol file", str(exc)) from None
    protocol = parse_protocol(read_toml(path, file, "protocol"), path)
    check_protocol(protocol, file)
    return protocol


def _display(path: Path) -> str:
    """The path as a person typed it, relative to the working directory when it lies below it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)

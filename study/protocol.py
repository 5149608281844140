"""The study protocol (SPEC 3.1): one TOML file, validated once on load into frozen dataclasses.

``load_protocol(path) -> Protocol`` reads the file with ``tomllib`` and checks every key: a wrong type, a
value out of range, a missing required key, an unknown key (typos must not pass silently) or a scene file
that does not exist raises ``study.errors.ConfigError(file, dotted_key, expected, got)``, one line.

Layout (``protocols/paper.toml`` is the full example; task, treatment and practice tables keep file order)::

    study_id = "vosapaper"            # letters and digits: it names data/<study_id>.db and the export files
    title = "..."
    planned_n = 18
    control_rate_hz = 10              # Hz, the control loop (30 also runs)
    speed_m_s = 0.05                  # m/s, end-effector speed at full command
    perception_rate_hz = 2            # Hz, VOSA's clustering rate (<= control_rate_hz)
    [camera]      width = 320, height = 240          # pixels, the simulated wrist camera
    [viewer]      eye, target (m, base frame), fov_deg, width, height, fullscreen, display: the participant's
                  window (a third-person view of the simulation with the heads-up display)
    [assistance]  w1, w2, alpha_function, alpha_low, alpha_high (piecewise / linear) or alpha_midpoint,
                  alpha_steepness (sigmoid), alpha_max, idle_takeover, normalise_input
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
import difflib
import hashlib
import importlib
import math
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from study.design import DESIGN_KINDS, ROMAN, DesignSpec, design_rows
from study.errors import ConfigError

TREATMENT_KINDS: tuple[str, ...] = ("teleop", "sag", "vosa")
ALPHA_FUNCTIONS: tuple[str, ...] = ("piecewise", "linear", "sigmoid")
COUNTER_KINDS: tuple[str, ...] = ("geometric", "yolo")
_NAME = re.compile(r"[a-z][a-z0-9_]{0,39}")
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


@dataclass(frozen=True)
class Viewer:
    """The participant's window: a third-person camera on the table and the window it is shown in.

    eye, target: where the camera is and what it looks at (m, base frame: x forward from the arm's base, y
    left, z up, table top at z = 0); the image's up is the world's +z. The default stands beside the arm,
    behind its base on its right, and frames the arm, the objects and the fixtures (x -0.1 to 1.0 m, y -0.4 to
    0.6 m, z 0 to 0.4 m). fov_deg: vertical field of view in degrees. width, height: the window in pixels
    (the view is rendered at this size). fullscreen: fill the monitor ``display`` (0 the first; a lab shows
    the participant's window full screen on a second monitor) at its own resolution, width and height unused.
    """

    eye: tuple[float, float, float] = (0.0, -1.25, 0.70)
    target: tuple[float, float, float] = (0.45, 0.10, 0.10)
    fov_deg: float = 40.0
    width: int = 960
    height: int = 640
    fullscreen: bool = False
    display: int = 0


@dataclass(frozen=True)
class AssistanceParams:
    """Prediction and arbitration parameters shared by every assisted treatment (SPEC 1.3-1.4).

    w1, w2: confidence weights (eq. 2). alpha_function: "piecewise" | "linear" | "sigmoid";
    alpha_params: that function's parameters (piecewise / linear: low, high; sigmoid: midpoint, steepness),
    dimensionless confidences. alpha_max: cap of alpha in (0, 1]. idle_takeover: the robot drives alone when
    the stick is released and c > 0.4. normalise_input: the stick vector is scaled to unit length.
    confidence_max: the upper clip of c (1; the authors used 0.8 in deceptive grasping). sensing_radius_m:
    VOSA updates its intents only within this distance (m) of the sensing pose (None: wherever the camera can
    see; the authors stopped updating once the end effector's x passed 0.45 m).
    """

    w1: float = 0.3
    w2: float = 0.7
    alpha_function: str = "piecewise"
    alpha_params: Mapping[str, float] = dataclasses.field(default_factory=lambda: {"low": 0.4, "high": 0.7})
    alpha_max: float = 0.8
    idle_takeover: bool = True
    normalise_input: bool = True
    confidence_max: float = 1.0
    sensing_radius_m: float | None = None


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

    def load_scene(self) -> Any:
        """Parse this task's scene with ``study.scenes.load_scene`` (a ConfigError if the scene is wrong)."""
        return _load_scene(self.scene_path)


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

    def scene_for(self, task: Task) -> Any:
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
        if not _scenes_available():
            raise RuntimeError("study.scenes is not installed: scenes cannot be parsed")
        return importlib.import_module("study.scenes").load_scene_text(entry.text, entry.path)

    def load_scenes(self) -> dict[str, Any]:
        """Parse every scene (tasks and practice) with ``study.scenes.load_scene``; {relative path: Scene}.

        Raises ConfigError for a bad scene. Without ``study.scenes`` installed, returns an empty dict.
        """
        if not _scenes_available():
            return {}
        out: dict[str, Any] = {}
        for t in (*self.tasks, *self.practice):
            if t.scene not in out:
                out[t.scene] = t.load_scene()
        return out

    def assistance_config(self, treatment: str | None = None) -> Any:
        """``vosa.assistance.AssistanceConfig`` from this protocol's parameters.

        Return to the sensing pose: ``auto_return`` comes from the assisted treatments and
        ``teleop_auto_return`` from the teleop ones; with ``treatment`` given, that treatment's own setting
        overrides the one of its kind. Only the fields AssistanceConfig declares are passed.
        """
        module = importlib.import_module("vosa.assistance")
        config_cls = module.AssistanceConfig
        a = self.assistance
        assisted = [t for t in self.treatments if t.kind != "teleop"]
        teleop = [t for t in self.treatments if t.kind == "teleop"]
        auto_return = assisted[0].auto_return if assisted else True
        teleop_auto_return = teleop[0].auto_return if teleop else False
        if treatment is not None:
            t = self.treatment(treatment)
            if t.kind == "teleop":
                teleop_auto_return = t.auto_return
            else:
                auto_return = t.auto_return
        candidates: dict[str, Any] = {
            "speed_m_s": self.speed_m_s,
            "w1": a.w1,
            "w2": a.w2,
            "alpha_function": a.alpha_function,
            "alpha_params": dict(a.alpha_params),
            "alpha_max": a.alpha_max,
            "idle_takeover": a.idle_takeover,
            "auto_return": auto_return,
            "teleop_auto_return": teleop_auto_return,
            "perception_rate_hz": self.perception_rate_hz,
            "confidence_clip": (0.0, a.confidence_max),
            "sensing_radius_m": a.sensing_radius_m,
        }
        names = {f.name for f in dataclasses.fields(config_cls)}
        return config_cls(**{k: v for k, v in candidates.items() if k in names})


    def perception_config(self) -> Any:
        """``vosa.perception.PerceptionConfig`` with this protocol's perception settings (the intent offset); a
        scene's crop and table height go on top of it (``study.scenes.scene_perception_config(scene, base)``)."""
        module = importlib.import_module("vosa.perception")
        return module.PerceptionConfig(intent_offset_m=self.perception.intent_offset_m)


def _scenes_available() -> bool:
    return importlib.util.find_spec("study.scenes") is not None


def _load_scene(path: Path) -> Any:
    if not _scenes_available():
        raise RuntimeError("study.scenes is not installed: scenes cannot be parsed")
    return importlib.import_module("study.scenes").load_scene(path)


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


class _Table:
    """Reads one TOML table, turning every mistake into a ConfigError with its dotted key; tracks unknown keys."""

    def __init__(self, file: str, data: Mapping[str, Any], prefix: str = "") -> None:
        self.file, self.data, self.prefix = file, data, prefix
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}{name}"

    def error(self, name: str, expected: str, got: object = None) -> ConfigError:
        return ConfigError(self.file, self.key(name), expected, got)

    def raw(self, name: str, required: bool, expected: str) -> Any:
        self.used.add(name)
        if name not in self.data:
            if required:
                # A required key that is missing is most often a typo of a key that is there.
                typo = difflib.get_close_matches(name, [k for k in self.data if k not in self.used], n=1, cutoff=0.8)
                if typo:
                    raise self.error(typo[0], f"no such key (unknown key; did you mean {name}?)")
                raise self.error(name, f"{expected} (the key is missing)")
            return None
        return self.data[name]

    def string(self, name: str, default: str | None = None, pattern: re.Pattern[str] | None = None,
               expected: str = "a non-empty string", choices: Sequence[str] | None = None) -> str:
        if choices:
            expected = " or ".join(f'"{c}"' for c in choices)
        value = self.raw(name, default is None, expected)
        if value is None:
            return default  # type: ignore[return-value]
        if not isinstance(value, str) or not value.strip():
            raise self.error(name, expected, value)
        if pattern is not None and not pattern.fullmatch(value):
            raise self.error(name, expected, value)
        if choices and value not in choices:
            raise self.error(name, expected, value)
        return value

    def text(self, name: str) -> str:
        """An optional free text (may be empty)."""
        value = self.raw(name, False, "a string")
        if value is None:
            return ""
        if not isinstance(value, str):
            raise self.error(name, "a string", value)
        return value

    def number(self, name: str, default: float | None = None, low: float | None = None, high: float | None = None,
               low_open: bool = False, expected: str | None = None) -> float:
        if expected is None:
            parts = []
            if low is not None:
                parts.append(f"{'>' if low_open else '>='} {low:g}")
            if high is not None:
                parts.append(f"<= {high:g}")
            expected = "a number" + (f" {' and '.join(parts)}" if parts else "")
        value = self.raw(name, default is None, expected)
        if value is None:
            return float(default)  # type: ignore[arg-type]
        # TOML booleans are Python ints; a true/false is never a number here.
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.error(name, expected, value)
        if low is not None and (value < low or (low_open and value == low)):
            raise self.error(name, expected, value)
        if high is not None and value > high:
            raise self.error(name, expected, value)
        return float(value)

    def integer(self, name: str, default: int | None = None, low: int | None = None, high: int | None = None) -> int:
        expected = "an integer"
        expected += f" >= {low}" if low is not None else ""
        expected += f" <= {high}" if high is not None else ""
        value = self.raw(name, default is None, expected)
        if value is None:
            return int(default)  # type: ignore[arg-type]
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, expected, value)
        if (low is not None and value < low) or (high is not None and value > high):
            raise self.error(name, expected, value)
        return value

    def numbers(self, name: str, length: int, default: tuple[float, ...]) -> tuple[float, ...]:
        """An optional list of ``length`` finite numbers (``default`` when the key is absent)."""
        expected = f"a list of {length} numbers"
        value = self.raw(name, False, expected)
        if value is None:
            return default
        if (not isinstance(value, list) or len(value) != length
                or not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                           for v in value)):
            raise self.error(name, expected, value)
        return tuple(float(v) for v in value)

    def boolean(self, name: str, default: bool | None = None) -> bool:
        value = self.raw(name, default is None, "true or false")
        if value is None:
            return bool(default)
        if not isinstance(value, bool):
            raise self.error(name, "true or false", value)
        return value

    def string_list(
        self, name: str, required: bool = True, expected: str = "a list of strings"
    ) -> tuple[str, ...] | None:
        value = self.raw(name, required, expected)
        if value is None:
            return None
        if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
            raise self.error(name, expected, value)
        return tuple(value)

    def table(self, name: str, required: bool = True) -> _Table | None:
        value = self.raw(name, required, "a table")
        if value is None:
            return None
        if not isinstance(value, dict):
            raise self.error(name, "a table", value)
        return _Table(self.file, value, f"{self.key(name)}.")

    def named_tables(self, name: str, required: bool = True) -> list[tuple[str, _Table]]:
        """A table of tables keyed by name ([tasks.pick_and_place], ...), in file order."""
        outer = self.table(name, required)
        if outer is None:
            return []
        out = []
        for child in outer.data:
            if not _NAME.fullmatch(child):
                raise outer.error(child, "a name of lower-case letters, digits and _ starting with a letter", child)
            out.append((child, outer.table(child)))  # type: ignore[misc]
        return out

    def done(self) -> None:
        """Refuse keys nobody read: a typo must not pass silently."""
        for name in self.data:
            if name not in self.used:
                near = difflib.get_close_matches(name, sorted(self.used), n=1, cutoff=0.7)
                hint = f"did you mean {near[0]}?" if near else "check its spelling"
                raise self.error(name, f"no such key (unknown key; {hint})")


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


def _existing_file(table: _Table, name: str, base: Path, check: bool, expected: str) -> tuple[str, Path]:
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


def _viewer(table: _Table | None) -> Viewer:
    """The ``[viewer]`` table (every key optional; defaults: ``Viewer()``)."""
    default = Viewer()
    if table is None:
        return default

    def point(name: str, fallback: tuple[float, float, float]) -> tuple[float, float, float]:
        value = table.raw(name, False, "")
        if value is None:
            return fallback
        expected = "a list of 3 numbers (x, y, z in metres, base frame)"
        if not isinstance(value, list) or len(value) != 3:
            raise table.error(name, expected, value)
        if not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value):
            raise table.error(name, expected, value)
        return (float(value[0]), float(value[1]), float(value[2]))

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
    )
    table.done()
    return viewer


def _parse(file: str, data: Mapping[str, Any], path: Path, check_files: bool) -> dict[str, Any]:
    base = path.parent
    top = _Table(file, data)
    fields: dict[str, Any] = {}
    fields["study_id"] = top.string(
        "study_id", pattern=_STUDY_ID,
        expected="letters and digits only, 1-40 characters (it names data/<study_id>.db and the export files)")
    fields["title"] = top.string("title")
    fields["planned_n"] = top.integer("planned_n", low=1)
    fields["control_rate_hz"] = top.number("control_rate_hz", low=1, high=1000)
    fields["speed_m_s"] = top.number("speed_m_s", low=0, high=0.5, low_open=True)
    fields["perception_rate_hz"] = top.number("perception_rate_hz", default=2.0, low=0, low_open=True,
                                              high=fields["control_rate_hz"])

    cam = top.table("camera", required=False)
    if cam is None:
        fields["camera"] = Camera()
    else:
        fields["camera"] = Camera(
            width=cam.integer("width", 320, 16, 4096), height=cam.integer("height", 240, 16, 4096)
        )
        cam.done()
    fields["viewer"] = _viewer(top.table("viewer", required=False))

    asst = top.table("assistance", required=False) or _Table(file, {}, "assistance.")
    alpha_function = asst.string("alpha_function", "piecewise", choices=ALPHA_FUNCTIONS)
    if alpha_function == "sigmoid":
        alpha_params = {"midpoint": asst.number("alpha_midpoint", 0.55, 0, 1),
                        "steepness": asst.number("alpha_steepness", 20.0, 0, low_open=True)}
    else:
        low_default, high_default = (0.4, 0.7) if alpha_function == "piecewise" else (0.0, 1.0)
        alpha_params = {"low": asst.number("alpha_low", low_default, 0, 1),
                        "high": asst.number("alpha_high", high_default, 0, 1)}
        if alpha_params["high"] <= alpha_params["low"]:
            raise asst.error("alpha_high", f"a number > alpha_low ({alpha_params['low']:g})", alpha_params["high"])
    fields["assistance"] = AssistanceParams(
        w1=asst.number("w1", 0.3, 0),
        w2=asst.number("w2", 0.7, 0),
        alpha_function=alpha_function,
        alpha_params=alpha_params,
        alpha_max=asst.number("alpha_max", 0.8, 0, 1, low_open=True),
        idle_takeover=asst.boolean("idle_takeover", True),
        normalise_input=asst.boolean("normalise_input", True),
        confidence_max=asst.number("confidence_max", 1.0, 0, 1, low_open=True),
        sensing_radius_m=(asst.number("sensing_radius_m", None, 0, low_open=True)
                          if asst.raw("sensing_radius_m", False, None) is not None else None),
    )
    asst.done()

    per = top.table("perception", required=False) or _Table(file, {}, "perception.")
    offset = per.numbers("intent_offset_m", 3, (0.0, 0.0, 0.0))
    if max(abs(v) for v in offset) > 0.2:
        # A centimetre-sized correction: more than 0.2 m is a unit mistake (mm) or a wrong frame.
        raise per.error("intent_offset_m", "a list of 3 numbers in metres, each within 0.2 of 0", list(offset))
    fields["perception"] = PerceptionParams(intent_offset_m=offset)  # type: ignore[arg-type]
    per.done()

    extra_files: list[tuple[str, str]] = []
    ctr = top.table("counter", required=False)
    if ctr is None:
        fields["counter"] = CounterConfig()
    else:
        kind = ctr.raw("kind", False, "")
        if kind == "oracle":
            raise ctr.error("kind", '"geometric" or "yolo" (the oracle counter is for tests and diagnostics, '
                                    "never a real study)", kind)
        kind = ctr.string("kind", "geometric", choices=COUNTER_KINDS)
        weights: Path | None = None
        if kind == "yolo":
            rel, weights = _existing_file(ctr, "weights", base, check_files,
                                          "a local YOLOv5 weights file (.pt or .onnx) relative to the protocol")
            if weights.suffix not in (".pt", ".onnx"):
                raise ctr.error("weights", "a .pt or .onnx file", rel)
            extra_files.append(("weights", rel))
        elif "weights" in ctr.data:
            raise ctr.error("weights", 'no weights unless kind = "yolo"', ctr.data["weights"])
        fields["counter"] = CounterConfig(kind=kind, weights=weights)
        ctr.done()

    treatments = []
    for name, tt in top.named_tables("treatments"):
        kind = tt.string("kind", choices=TREATMENT_KINDS)
        treatments.append(Treatment(name=name, kind=kind, auto_return=tt.boolean("auto_return", kind != "teleop")))
        tt.done()
    if not 1 <= len(treatments) <= len(ROMAN):
        raise top.error("treatments", f"1 to {len(ROMAN)} treatments", len(treatments))
    fields["treatments"] = tuple(treatments)
    treatment_names = tuple(t.name for t in treatments)

    scene_files: list[str] = []
    tasks = []
    for name, tt in top.named_tables("tasks"):
        rel, scene_path = _existing_file(tt, "scene", base, check_files, "a scene file relative to the protocol")
        scene_files.append(rel)
        tasks.append(Task(
            name=name, scene=rel, scene_path=scene_path,
            time_limit_s=tt.number("time_limit_s", low=0, low_open=True),
            max_attempts=tt.integer("max_attempts", 3, 1, 100),
            instructions=tt.text("instructions"),
        ))
        tt.done()
    if not tasks:
        raise top.error("tasks", "at least one task")
    fields["tasks"] = tuple(tasks)

    practice = []
    for name, pt in top.named_tables("practice", required=False):
        rel, scene_path = _existing_file(pt, "scene", base, check_files, "a scene file relative to the protocol")
        scene_files.append(rel)
        treatment = pt.string("treatment", choices=treatment_names)
        practice.append(PracticeTask(
            name=name, scene=rel, scene_path=scene_path, treatment=treatment,
            time_limit_s=pt.number("time_limit_s", low=0, low_open=True),
            max_attempts=pt.integer("max_attempts", 3, 1, 100),
            instructions=pt.text("instructions"),
        ))
        pt.done()
    task_names = {t.name for t in tasks}
    for p in practice:
        if p.name in task_names:
            raise ConfigError(file, f"practice.{p.name}", "a name different from every task's", p.name)
    fields["practice"] = tuple(practice)

    des = top.table("design", required=False)
    if des is None:
        fields["design"] = DesignSpec()
    else:
        kind = des.string("kind", "williams", choices=DESIGN_KINDS)
        seed = des.integer("seed", low=0) if kind == "random" else None
        order = None
        if kind == "fixed":
            order = des.string_list("order", expected=f"a list of the treatment names {list(treatment_names)}")
            if order is None or sorted(order) != sorted(treatment_names):
                raise des.error("order", f"each of the treatments {list(treatment_names)} once", list(order or ()))
        for key in ("seed", "order"):
            if key in des.data and key not in des.used:
                raise des.error(key, f"no {key} for a {kind} design", des.data[key])
        fields["design"] = DesignSpec(kind=kind, seed=seed, order=order)
        des.done()

    fields["questionnaire"] = _questionnaire(top.table("questionnaire"))  # type: ignore[arg-type]

    pref = top.table("preference")
    expected_options = (*ROMAN[: len(treatments)], "none")
    options = pref.string_list("options", required=False) or expected_options
    if tuple(options) != expected_options:
        raise pref.error("options", f"{list(expected_options)} (one blinded label per treatment, then none)",
                         list(options))
    fields["preference"] = PreferenceQuestion(text=pref.string("text"), options=tuple(options),
                                              comment=pref.boolean("comment", True))
    pref.done()
    top.done()
    fields["_named_files"] = [("scene", rel) for rel in scene_files] + extra_files
    return fields


def _questionnaire(q: _Table) -> Questionnaire:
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


def _toml(text: str, file: str) -> dict[str, Any]:
    """The TOML document ``text``; a ConfigError naming ``file`` when it is not valid TOML."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(file, "(file)", "valid TOML", str(exc)) from None
    except RecursionError:
        raise ConfigError(file, "(file)", "TOML nested a few levels deep", "nested too deeply") from None


def questionnaire_from_text(text: str, file: str) -> Questionnaire:
    """Only the ``[questionnaire]`` table of a protocol's TOML ``text`` (``file`` names it in errors), checked
    by the rules ``load_protocol`` applies to it: what the analysis reads from a study's stored protocol,
    without needing its scenes or the rest of the protocol to be valid under this version.
    ConfigError on a mistake in it."""
    data = _toml(text, file)
    top = _Table(file, data)
    return _questionnaire(top.table("questionnaire"))  # type: ignore[arg-type]


def parse_protocol(text: str, path: Path | str, files: Sequence[ProtocolFile] | None = None) -> Protocol:
    """Validate protocol ``text`` as if read from ``path`` (scenes resolve relative to its folder).

    With ``files`` None the named files must exist and are hashed from disk (``load_protocol``); with
    ``files`` given (e.g. the copies a study database stored at init) they are taken as they are and nothing
    on disk is read or checked.
    """
    path = Path(path).resolve()
    file = _display(path)
    data = _toml(text, file)
    fields = _parse(file, data, path, check_files=files is None)
    named = fields.pop("_named_files")
    if files is None:
        entries = [ProtocolFile("protocol", path.name, path, sha256_hex(text.encode("utf-8")), text=text)]
        seen = set()
        for role, rel in named:
            if rel not in seen:
                seen.add(rel)
                entries.append(_file_entry(role, rel, path.parent))
        files = tuple(entries)
    files = tuple(files)
    return Protocol(path=path, text=text, files=files, hash=protocol_hash(files), **fields)


def load_protocol(path: Path | str) -> Protocol:
    """Read and validate the protocol at ``path``; ConfigError (one line: file, key, expected) on any mistake."""
    path = Path(path)
    try:
        file = _display(path)
        path.stat()
    except FileNotFoundError:
        raise ConfigError(str(path), "(file)", "an existing protocol TOML file", "no such file") from None
    except (OSError, ValueError, RuntimeError) as exc:  # a NUL byte, a symbolic link loop, a path too long
        raise ConfigError(repr(str(path)), "(file)", "a usable path to a protocol TOML file", str(exc)) from None
    if not path.is_file():
        raise ConfigError(file, "(file)", "an existing protocol TOML file", "not a file")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(file, "(file)", "UTF-8 text", f"undecodable byte at offset {exc.start}") from None
    except OSError as exc:
        raise ConfigError(file, "(file)", "a readable file", exc.strerror) from None
    return parse_protocol(text, path)


def flatten_toml(text: str) -> dict[str, Any]:
    """{dotted key: value} of a TOML document (lists of tables by index), for a short diff of two versions."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return {"(file)": "not valid TOML"}
    out: dict[str, Any] = {}

    def walk(value: Any, prefix: str) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(v, f"{prefix}.{k}" if prefix else k)
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for i, v in enumerate(value):
                walk(v, f"{prefix}[{i}]")
        else:
            out[prefix] = value

    walk(data, "")
    return out


def diff_keys(old_text: str, new_text: str, limit: int = 5) -> list[str]:
    """A short list of what changed between two TOML texts: "key: old -> new", "key added", "key removed"."""
    old, new = flatten_toml(old_text), flatten_toml(new_text)
    changes = []
    for key in sorted(old.keys() | new.keys()):
        if key not in new:
            changes.append(f"{key} removed")
        elif key not in old:
            changes.append(f"{key} added")
        elif old[key] != new[key]:
            changes.append(f"{key}: {old[key]!r} -> {new[key]!r}")
    if len(changes) > limit:
        changes = [*changes[:limit], f"and {len(changes) - limit} more"]
    return changes


def _display(path: Path) -> str:
    """The path as a person typed it, relative to the working directory when it lies below it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)

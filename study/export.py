"""Export a study database as tidy CSVs in the psych-DS layout, the analysis's input.

``export_study(db_path, out_dir) -> Path`` writes::

    out_dir/
      dataset_description.json          schema.org Dataset: name, description, variableMeasured (every column)
      codebook.csv                      table, column, type, unit, description: one row per column per table,
                                        then one per questionnaire item (its text, anchors, direction, label)
      data/study-<id>_table-<name>_data.csv   for name in TABLES (participants, allocations, demographics,
                                        attempts, measures, trajectories, intents, answers, preferences, events)
      materials/                        the protocol and scene files as stored at init

``measures`` is the long table the analysis reads: one row per (participant, task, treatment, measure) per
finished study attempt for time_s, input_magnitude and input_integral_s, plus one row per Likert answer
(measure = the item id); ``counted`` marks the rows that count: the successful attempt of a treatment (the
paper's rule: re-attempt after a failure, the successful one is analysed) and every answer. Demographics stay
in their own table, never joined into trial data. Practice attempts appear in ``attempts`` (block =
"practice") but not in ``measures``.

The export is built in a temporary folder beside ``out_dir`` and renamed into place, so ``out_dir`` is either
the previous export or the complete new one, never a half-written mix; a folder holding files the export did
not write (its manifest, ``.vosa-study-files.json``, lists its own) is refused, and nothing else is deleted.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from study.design import roman
from study.outputs import claim, publish
from study.protocol import Questionnaire
from study.storage import StudyStore


@dataclass(frozen=True)
class Column:
    """One column of an export table: name, type (string | integer | number | boolean | datetime | json),
    unit ("" when none) and description."""

    name: str
    type: str
    unit: str
    description: str


def _c(name: str, type_: str, unit: str, description: str) -> Column:
    return Column(name, type_, unit, description)


_P = _c("participant", "string", "", "pseudonymous participant code")
_SIM = _c("simulated", "boolean", "", "true for a simulated participant (pilot), false for a person")
_TASK = _c("task", "string", "", "task name from the protocol (practice task name for practice attempts)")
_TREAT = _c("treatment", "string", "", "treatment name (teleop / sag / vosa in the paper's protocol); unblinded")
_POS = _c("position", "integer", "", "0-based place of the treatment in the participant's order for the task")
_LABEL = _c("label", "string", "", "blinded label the participant saw: I, II, III by position")
_AID = _c("attempt_id", "integer", "", "attempt identifier, unique in the study (joins trajectories to attempts)")
_ATT = _c("attempt", "integer", "", "attempt number for this participant, task and treatment, from 1")

TABLES: dict[str, tuple[Column, ...]] = {
    "participants": (
        _P,
        _c("enrollment_index", "integer", "", "0-based enrollment order (sets the counterbalanced allocation)"),
        _SIM,
        _c("enrolled_at", "datetime", "ISO 8601 UTC", "when the participant was enrolled"),
    ),
    "allocations": (_P, _SIM, _c("task", "string", "", "task name"), _POS, _LABEL, _TREAT),
    "demographics": (
        _P,
        _c("age", "integer", "years", "self-reported age; empty when not given"),
        _c("gender", "string", "", "self-reported gender as given; empty when not given"),
        _c("handedness", "string", "", "left / right / ambidextrous; empty when not given"),
        _c("robot_experience", "integer", "rating 1-7", "prior robot experience, 1 none to 7 expert"),
        _c("game_experience", "integer", "rating 1-7", "prior video game experience, 1 none to 7 expert"),
    ),
    "attempts": (
        _AID,
        _P,
        _SIM,
        _c("block", "string", "", "practice or task"),
        _TASK,
        _TREAT,
        _c("position", "integer", "", "0-based place of the treatment in the task's order; empty for practice"),
        _c("label", "string", "", "blinded label (I, II, III); empty for practice"),
        _ATT,
        _c("started_at", "number", "s (Unix time)", "when the experimenter started the attempt"),
        _c("ended_at", "number", "s (Unix time)", "when the attempt ended; empty if interrupted"),
        _c("outcome", "string", "", "success / failure / aborted / interrupted; empty if still running"),
        _c("reason", "string", "", "why it failed, was aborted or interrupted"),
        _c("completion_time_s", "number", "s", "from the experimenter's start to success (or to the end)"),
        _c("input_magnitude", "number", "0.1 s at full deflection",
           "joystick input magnitude as the authors computed it: 10 x integral of ||u_h|| dt"),
        _c("input_integral_s", "number", "s", "integral of ||u_h|| dt over the attempt"),
        _c("mode_switches", "integer", "count", "x-y / z mode switches (B button)"),
        _c("gripper_actions", "integer", "count", "gripper open and close commands"),
        _c("counted", "boolean", "", "true for the attempt the analysis uses: the successful one"),
        _c("extra", "json", "", "further measures the session runner reported, as a JSON object"),
    ),
    "measures": (
        _P,
        _TASK,
        _TREAT,
        _c("measure", "string", "",
           "time_s (s), input_magnitude (0.1 s at full deflection), input_integral_s (s), or a Likert item id "
           "(answer on the questionnaire's scale)"),
        _c("value", "number", "see measure", "the measure's value; empty when the attempt did not report it"),
        _SIM,
        _c("attempt", "integer", "", "attempt number the value comes from; empty for Likert answers"),
        _c("outcome", "string", "", "that attempt's outcome; empty for Likert answers"),
        _c("counted", "boolean", "", "true for the rows that count: the successful attempt, every answer"),
        _POS,
    ),
    "trajectories": (
        _AID,
        _P,
        _TASK,
        _TREAT,
        _ATT,
        _c("seq", "integer", "", "sample number within the attempt, from 0"),
        _c("time_s", "number", "s", "world clock time of the sample"),
        *(_c(f"ee_{a}", "number", "m", f"end-effector {a}, base frame") for a in "xyz"),
        *(_c(f"uh_{a}", "number", "", f"human command direction {a} (stick, after mapping), base frame")
          for a in "xyz"),
        *(_c(f"ur_{a}", "number", "", f"robot direction to the predicted goal {a}, base frame") for a in "xyz"),
        *(_c(f"u_{a}", "number", "", f"blended command direction {a} (times speed_m_s = velocity)") for a in "xyz"),
        _c("alpha", "number", "", "arbitration weight of the robot, 0-1"),
        _c("predicted_index", "integer", "", "index of the predicted goal in this tick's goals; empty for none"),
        *(_c(f"pred_{a}", "number", "m", f"predicted goal {a}, base frame") for a in "xyz"),
        _c("confidences", "json", "", "every goal's confidence this tick, JSON array (order of goals)"),
        _c("goals", "json", "m", "this tick's goals, JSON array of [x, y, z], base frame"),
        _c("phase", "string", "", "assistance phase (object_sensing, grasping, placing, active_sensing...)"),
        _c("mode", "string", "", "joystick control mode: xy or z"),
        _c("gripper_closed", "boolean", "", "true while the gripper is closed"),
        _c("homing", "boolean", "", "true while the arm returns to the sensing pose"),
        _c("extra", "json", "", "further per-tick values the runner logged, JSON object"),
    ),
    "intents": (
        _AID,
        _P,
        _TASK,
        _TREAT,
        _ATT,
        _c("set_seq", "integer", "", "number of the intent set within the attempt, from 0"),
        _c("time_s", "number", "s", "world clock time from which the set holds"),
        _c("frozen", "boolean", "", "true when the set was carried over, not updated from the frame"),
        _c("reason", "string", "", "why the set was frozen"),
        _c("count", "integer", "", "object count the counter gave"),
        _c("intent_index", "integer", "", "index of the intent in the set; empty for an empty set"),
        *(_c(a, "number", "m", f"intent position {a}, base frame") for a in "xyz"),
        _c("point_count", "integer", "points", "points in the intent's cluster (0 when not perceived)"),
    ),
    "answers": (
        _P,
        _SIM,
        _c("task", "string", "", "task name"),
        _TREAT,
        _POS,
        _LABEL,
        _c("item", "string", "", "questionnaire item id"),
        _c("value", "integer", "scale point", "the confirmed answer on the questionnaire's scale"),
        _c("higher_is_better", "boolean", "", "true when higher answers are better for this item"),
        _c("answered_at", "datetime", "ISO 8601 UTC", "when the answer was confirmed"),
    ),
    "preferences": (
        _P,
        _SIM,
        _c("task", "string", "", "task name"),
        _c("preference", "string", "", "the preferred treatment (unblinded name), or none for no preference"),
        _c("label", "string", "", "what the participant answered: the blinded label (I, II, III) or none"),
        _c("comment", "string", "", "the participant's optional comment"),
        _c("answered_at", "datetime", "ISO 8601 UTC", "when the preference was confirmed"),
    ),
    "events": (
        _c("event_id", "integer", "", "event number, in order"),
        _c("participant", "string", "", "participant code; empty for study-wide events"),
        _c("at", "datetime", "ISO 8601 UTC", "when it happened"),
        _c("kind", "string", "", "enrolled, note, abort, session_start, session_end, disconnect, ..."),
        _c("payload", "json", "", "the event's details, JSON object"),
    ),
}


def table_file_name(study_id: str, table: str) -> str:
    """psych-DS data file name: ``study-<id>_table-<name>_data.csv``."""
    return f"study-{study_id}_table-{table}_data.csv"


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return value


def _write(path: Path, columns: Sequence[Column], rows: Iterable[Sequence[Any]]) -> int:
    n = 0
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow([c.name for c in columns])
        for row in rows:
            if len(row) != len(columns):
                raise AssertionError(f"{path.name}: row of {len(row)} cells for {len(columns)} columns")
            w.writerow([_cell(v) for v in row])
            n += 1
    return n


def _intent_rows(conn: Any) -> Iterator[tuple[Any, ...]]:
    cur = conn.execute(
        "SELECT i.attempt_id, a.code, a.task, a.treatment, a.attempt, i.seq, i.t, i.frozen, i.reason, i.count, "
        "i.intents FROM intents i JOIN attempts a ON a.id = i.attempt_id ORDER BY i.attempt_id, i.seq"
    )
    for *head, frozen, reason, count, payload in cur:
        items = json.loads(payload)
        if not items:
            yield (*head, bool(frozen), reason, count, None, None, None, None, None)
        for k, it in enumerate(items):
            pos = it.get("position") or [None, None, None]
            yield (*head, bool(frozen), reason, count, k, *pos[:3], it.get("point_count"))


def export_study(db_path: Path | str, out_dir: Path | str) -> Path:
    """Export the study in ``db_path`` to ``out_dir`` (see the module docstring); returns ``out_dir``.

    ``out_dir`` may be new, an empty folder, or an earlier export (its own files, listed in its manifest, are
    replaced); a folder holding anything else is refused with a UserError before anything is written, and
    nothing but the earlier export's own files is ever deleted (``study.outputs``).
    """
    folder = claim(out_dir, "export", "export")
    with StudyStore.open(db_path, verify=False) as store:

        def build(tmp: Path) -> None:
            (tmp / "data").mkdir()
            conn = store.connection
            # One read transaction: a consistent snapshot even while a session is writing (WAL readers see a
            # fixed commit).
            conn.execute("BEGIN")
            try:
                counts = _write_tables(store, tmp / "data")
                _write_materials(store, tmp / "materials")
            finally:
                conn.execute("COMMIT")
            _write_codebook(tmp / "codebook.csv", store.protocol.questionnaire)
            _write_description(store, tmp / "dataset_description.json", counts)

        publish(folder, build)
    return folder.path


def _write_tables(store: StudyStore, data_dir: Path) -> dict[str, int]:
    """Write every table of ``TABLES`` into ``data_dir``; {table: rows written}."""
    conn = store.connection
    p = store.protocol
    keys = _Keys.read(conn, p.task_names)
    simulated, positions = keys.simulated, keys.positions
    counts: dict[str, int] = {}

    def path(name: str) -> Path:
        return data_dir / table_file_name(p.study_id, name)

    counts["participants"] = _write(
        path("participants"),
        TABLES["participants"],
        conn.execute("SELECT code, enrollment_index, simulated = 1, enrolled_at FROM participants "
                     "ORDER BY enrollment_index"),
    )
    alloc_rows = conn.execute("SELECT code, task, position, treatment FROM allocations").fetchall()
    alloc_rows.sort(key=lambda r: (keys.enrollment[r[0]], keys.order_index.get(r[1], 99), r[2]))
    counts["allocations"] = _write(
        path("allocations"),
        TABLES["allocations"],
        ((code, simulated[code], task, pos, _label(pos), t) for code, task, pos, t in alloc_rows),
    )
    counts["demographics"] = _write(
        path("demographics"),
        TABLES["demographics"],
        conn.execute(
            "SELECT d.code, d.age, d.gender, d.handedness, d.robot_experience, d.game_experience "
            "FROM demographics d JOIN participants p ON p.code = d.code ORDER BY p.enrollment_index"
        ),
    )
    attempt_rows = _attempt_rows(conn, keys)
    counts["attempts"] = _write(path("attempts"), TABLES["attempts"], attempt_rows)
    items = {it.id: it for it in p.questionnaire.items}
    answers = _sorted_answers(conn, keys, list(items))
    counts["measures"] = _write(path("measures"), TABLES["measures"], _measure_rows(attempt_rows, answers, keys))
    counts["trajectories"] = _write(path("trajectories"), TABLES["trajectories"], _trajectory_rows(conn))
    counts["intents"] = _write(path("intents"), TABLES["intents"], _intent_rows(conn))
    counts["answers"] = _write(
        path("answers"),
        TABLES["answers"],
        (
            (code, simulated[code], task, treatment, positions.get((code, task, treatment)),
             _label(positions.get((code, task, treatment))), item, value,
             items[item].higher_is_better if item in items else None, at)
            for code, task, treatment, item, value, at in answers
        ),
    )
    prefs = conn.execute(
        "SELECT code, task, preference, treatment, comment, answered_at FROM preferences"
    ).fetchall()
    prefs.sort(key=lambda r: (keys.enrollment[r[0]], keys.order_index.get(r[1], 99)))
    counts["preferences"] = _write(
        path("preferences"),
        TABLES["preferences"],
        ((code, simulated[code], task, t or "none", pref, comment, at) for code, task, pref, t, comment, at in prefs),
    )
    counts["events"] = _write(
        path("events"), TABLES["events"], conn.execute("SELECT id, code, at, kind, payload FROM events ORDER BY id")
    )
    return counts


@dataclass(frozen=True)
class _Keys:
    """What the tables' rows are labelled and sorted by: each participant's simulated flag and enrollment
    index, each task's place in the protocol, and each (participant, task, treatment)'s 0-based position in
    the participant's order."""

    simulated: dict[str, bool]
    enrollment: dict[str, int]
    order_index: dict[str, int]
    positions: dict[tuple[str, str, str], int]

    @classmethod
    def read(cls, conn: Any, task_names: Sequence[str]) -> _Keys:
        """The keys from the database (``conn``) and the protocol's task names, in order."""
        return cls(
            simulated={code: bool(sim) for code, sim in conn.execute("SELECT code, simulated FROM participants")},
            enrollment={code: i for code, i in conn.execute("SELECT code, enrollment_index FROM participants")},
            order_index={t: i for i, t in enumerate(task_names)},
            positions={
                (code, task, treatment): pos
                for code, task, pos, treatment in conn.execute(
                    "SELECT code, task, position, treatment FROM allocations")
            },
        )


def _attempt_rows(conn: Any, keys: _Keys) -> list[tuple[Any, ...]]:
    """The attempts table's rows in enrollment order, each marked counted when it is the treatment's last
    successful study attempt (the one the analysis uses)."""
    attempts = conn.execute(
        "SELECT a.id, a.code, a.block, a.task, a.treatment, a.attempt, a.started_at, a.ended_at, a.outcome, "
        "a.reason, a.completion_time_s, a.input_magnitude, a.input_integral_s, a.mode_switches, "
        "a.gripper_actions, a.extra FROM attempts a JOIN participants p ON p.code = a.code "
        "ORDER BY p.enrollment_index, a.id"
    ).fetchall()
    # The attempt that counts per (participant, task, treatment): the last successful study attempt.
    counted: dict[tuple[str, str, str], int] = {}
    for r in attempts:
        if r[2] == "task" and r[8] == "success":
            counted[(r[1], r[3], r[4])] = r[0]
    attempt_rows = []
    for r in attempts:
        aid, code, block, task, treatment = r[:5]
        pos = keys.positions.get((code, task, treatment)) if block == "task" else None
        is_counted = counted.get((code, task, treatment)) == aid
        attempt_rows.append(
            (aid, code, keys.simulated[code], block, task, treatment, pos, _label(pos), *r[5:15], is_counted, r[15])
        )
    return attempt_rows


def _sorted_answers(conn: Any, keys: _Keys, item_ids: Sequence[str]) -> list[tuple[Any, ...]]:
    """(code, task, treatment, item, value, answered_at) of every answer, by enrollment, task, position and
    the questionnaire's item order."""
    answers: list[tuple[Any, ...]] = conn.execute(
        "SELECT code, task, treatment, item, value, answered_at FROM answers").fetchall()
    item_order = {item_id: i for i, item_id in enumerate(item_ids)}
    answers.sort(key=lambda r: (keys.enrollment[r[0]], keys.order_index.get(r[1], 99),
                                keys.positions.get((r[0], r[1], r[2]), 99), item_order.get(r[3], 99)))
    return answers


def _measure_rows(attempt_rows: Sequence[tuple[Any, ...]], answers: Sequence[tuple[Any, ...]],
                  keys: _Keys) -> list[tuple[Any, ...]]:
    """The long measures table: time_s, input_magnitude and input_integral_s of every finished study attempt,
    and every Likert answer (counted), by enrollment, task and position."""
    measure_rows = []
    for r in attempt_rows:
        _, code, sim, block, task, treatment, pos = r[:7]
        outcome, attempt_no = r[11], r[8]
        if block != "task" or outcome is None:
            continue
        is_counted = r[18]
        for measure, value in (("time_s", r[13]), ("input_magnitude", r[14]), ("input_integral_s", r[15])):
            measure_rows.append((code, task, treatment, measure, value, sim, attempt_no, outcome, is_counted, pos))
    for code, task, treatment, item, value, _ in answers:
        measure_rows.append((code, task, treatment, item, value, keys.simulated[code], None, None, True,
                             keys.positions.get((code, task, treatment))))
    measure_rows.sort(key=lambda r: (keys.enrollment[r[0]], keys.order_index.get(r[1], 99),
                                     r[9] if r[9] is not None else 99))
    return measure_rows


def _trajectory_rows(conn: Any) -> Iterator[list[Any]]:
    """Every trajectory sample joined to its attempt, in attempt and sample order; flags as booleans."""
    return _with_booleans(conn.execute(
        "SELECT t.attempt_id, a.code, a.task, a.treatment, a.attempt, t.seq, t.t, t.ee_x, t.ee_y, t.ee_z, "
        "t.uh_x, t.uh_y, t.uh_z, t.ur_x, t.ur_y, t.ur_z, t.u_x, t.u_y, t.u_z, t.alpha, t.predicted_index, "
        "t.pred_x, t.pred_y, t.pred_z, t.confidences, t.goals, t.phase, t.mode, t.gripper_closed, t.homing, "
        "t.extra FROM trajectory t JOIN attempts a ON a.id = t.attempt_id ORDER BY t.attempt_id, t.seq"
    ), (28, 29))


def _with_booleans(rows: Iterable[Sequence[Any]], indices: tuple[int, ...]) -> Iterator[list[Any]]:
    """SQLite's 0 / 1 flags at ``indices`` as booleans (written true / false), empty stays empty."""
    for row in rows:
        out = list(row)
        for i in indices:
            if out[i] is not None:
                out[i] = bool(out[i])
        yield out


def _label(position: int | None) -> str | None:
    return None if position is None else roman(position)


def _write_materials(store: StudyStore, folder: Path) -> None:
    rows = store.connection.execute("SELECT role, relpath, content FROM protocol_files ORDER BY position").fetchall()
    for role, relpath, content in rows:
        if content is None:
            continue
        target = (folder / relpath).resolve()
        # A scene path with ".." must not escape the export folder.
        if not target.is_relative_to(folder.resolve()):
            target = folder / Path(relpath).name
        if role == "protocol":
            target = folder / Path(relpath).name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(content, encoding="utf-8")


def codebook_rows(questionnaire: Questionnaire) -> list[tuple[str, str, str, str, str]]:
    """(table, column, type, unit, description) for every column of every exported table, then for each
    questionnaire item the values it gives the measures and answers tables (``value`` where measure / item is
    the item's id): its text, anchors, direction and label, as the protocol states them."""
    rows = [(table, c.name, c.type, c.unit, c.description) for table, cols in TABLES.items() for c in cols]
    low, high = questionnaire.scale_min, questionnaire.scale_max
    for item in questionnaire.items:
        points = (low, high) if len(item.anchors) == 2 else tuple(range(low, high + 1))
        anchors = ", ".join(f"{p} = {a}" for p, a in zip(points, item.anchors, strict=True))
        what = (f'"{item.text}" ({anchors}); {"higher" if item.higher_is_better else "lower"} is better; '
                f"Table I label {item.label!r}")
        for table, key in (("measures", "measure"), ("answers", "item")):
            rows.append((table, "value", "integer", f"scale point {low}-{high}", f"{key} = {item.id}: {what}"))
    return rows


def _write_codebook(path: Path, questionnaire: Questionnaire) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["table", "column", "type", "unit", "description"])
        w.writerows(codebook_rows(questionnaire))


def _write_description(store: StudyStore, path: Path, counts: dict[str, int]) -> None:
    p = store.protocol
    variables: dict[str, dict[str, Any]] = {}
    for table, cols in TABLES.items():
        for c in cols:
            entry = variables.setdefault(
                c.name, {"@type": "PropertyValue", "name": c.name, "description": c.description}
            )
            if c.unit and "unitText" not in entry:
                entry["unitText"] = c.unit
            entry.setdefault("tables", []).append(table)
    for entry in variables.values():
        entry["description"] = f"{entry['description']} (tables: {', '.join(entry.pop('tables'))})"
    description = {
        "@context": "https://schema.org",
        "@type": "Dataset",
        "name": p.title,
        "description": (
            f"Within-subjects shared-autonomy user study '{p.study_id}': {len(p.tasks)} tasks "
            f"({', '.join(p.task_names)}) under {len(p.treatments)} treatments ({', '.join(p.treatment_names)}), "
            f"{p.design.kind} counterbalancing, {counts['participants']} participants enrolled "
            f"(planned {p.planned_n}). Exported by vosa-study from its SQLite database; the protocol (sha256 "
            f"{p.hash}) is in materials/. Column definitions: codebook.csv."
        ),
        "identifier": p.study_id,
        "dateCreated": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "variableMeasured": list(variables.values()),
    }
    path.write_text(json.dumps(description, indent=2) + "\n", encoding="utf-8")

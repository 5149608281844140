"""The study database: one SQLite file per study, every confirmed thing committed when it happens.

The package: ``schema`` (tables and migrations), ``gate`` (connections and the one gate every command opens a
database through), ``records`` (what the store returns; code and demographics checks), ``trajectory`` (the
background writer of samples), ``store`` (``StudyStore``: creating, opening, the protocol check), composing
one module per idea: ``enrollment``, ``locks`` (``ParticipantLocked``), ``attempts``, ``answers``,
``events``, ``backup``.

``StudyStore`` is the only writer of study data. Durability: WAL journal, ``synchronous=FULL``, foreign keys on,
a busy timeout, and every event, answer, step and attempt outcome in its own transaction, so a crash, a Ctrl-C
or a power cut loses at most the trajectory samples of the last half second. Trajectory samples go through a
``TrajectoryWriter``: the control loop only enqueues; a background thread with its own connection commits
them in batches (at least every ``flush_interval_s``, 0.5 s, and at the attempt's end).

The session runner's API (all participant codes are matched case-insensitively)::

    store = StudyStore.create("data/vosapaper.db", load_protocol("protocols/paper.toml"))   # init
    store = StudyStore.open("data/vosapaper.db")          # refuses a protocol changed after enrollment
    p = store.enroll("P07", {"age": 25}, simulated=False) # or enroll(None) -> next free P01, P02, ...
    store.allocation("P07")                               # {"pick_and_place": ("sag", "teleop", "vosa"), ...}
    with store.lock("P07"):                               # no second process can run P07 (else ParticipantLocked)
        done = store.completed_steps("P07")               # {"practice/1", ...}; see Protocol.step_keys
        store.mark_interrupted_attempts("P07")            # attempts cut off by a crash -> "interrupted"
        a = store.begin_attempt("P07", "pick_and_place", "sag", phase="task", started_at=time.time())
        with store.trajectory_writer(a) as w:
            w.append({"time": 0.1, "ee_position": ee, "u_h": uh, "u_r": ur, "u": u, "alpha": 0.3,
                      "predicted_index": 1, "predicted_goal": g, "confidences": c, "phase": "grasping"})
            store.record_intents(a, 0.1, intent_set)      # when the intent set changes
        store.finish_attempt(a, "success", "", {"completion_time_s": 41.2, "input_magnitude": 180.3,
                             "input_integral_s": 18.03, "mode_switches": 4, "gripper_actions": 2,
                             "ended_at": time.time()})
        store.record_step_done("P07", "task/pick_and_place/sag/attempt")
        store.save_answer("P07", "pick_and_place", "sag", "trust", 6)
        store.save_preference("P07", "pick_and_place", "II", "comment")
        store.log_event("P07", "note", {"text": "participant asked for a break"})

Times: ``started_at`` / ``ended_at`` of attempts are Unix times in seconds (``time.time()``); trajectory and
intent ``time`` is seconds on the world's clock (``Observation.time``); other timestamps are ISO 8601 UTC
strings set by the store. Positions are metres in the robot's base frame.
"""

from __future__ import annotations

from study.storage.gate import BUSY_TIMEOUT_MS, StorageError
from study.storage.locks import ParticipantLocked
from study.storage.records import (
    DEMOGRAPHIC_KEYS,
    HANDEDNESS,
    MEASURE_KEYS,
    OUTCOMES,
    PHASES,
    Answer,
    Attempt,
    Demographics,
    Event,
    Participant,
    Preference,
    Progress,
    validate_code,
    validate_demographics,
)
from study.storage.schema import MIGRATIONS, SCHEMA_VERSION
from study.storage.store import DATA_DIR, PILOT_EVENT, StudyStore, default_db_path, is_pilot_db, resolve_db_path
from study.storage.trajectory import TrajectoryWriter

__all__ = [
    "BUSY_TIMEOUT_MS",
    "DATA_DIR",
    "DEMOGRAPHIC_KEYS",
    "HANDEDNESS",
    "MEASURE_KEYS",
    "MIGRATIONS",
    "OUTCOMES",
    "PHASES",
    "PILOT_EVENT",
    "SCHEMA_VERSION",
    "Answer",
    "Attempt",
    "Demographics",
    "Event",
    "Participant",
    "ParticipantLocked",
    "Preference",
    "Progress",
    "StorageError",
    "StudyStore",
    "TrajectoryWriter",
    "default_db_path",
    "is_pilot_db",
    "resolve_db_path",
    "validate_code",
    "validate_demographics",
]

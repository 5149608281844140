"""The pilot (design 3.7): the whole protocol run unattended with simulated participants, then the analysis.

``run_pilot`` enrolls N simulated participants (``simulated = 1`` in the database, hence in the export and the
report), runs each one's session through the real session runner (``study.session.run_session``: practice,
every task and treatment, re-attempts, questionnaires, preferences) in a pool of worker processes, each with
its own PyBullet world and its own connection to the study database (SQLite in WAL mode serialises the
writers), and then exports the data and runs the analysis into the output folder.

Who does what in a worker:

* the input device is a ``PilotOperator`` (``study.simulated.SimulatedOperator``), a fresh one per attempt,
  with the participant's parameters; when the attempt ends it stores what it experienced as a
  ``simulated_experience`` event;
* the experimenter is ``study.session.AutoExperimenter`` (start every attempt, re-attempt failures while
  attempts are left);
* the participant is ``SimulatedParticipant``: it reads its experiences and the stored attempts back from the
  database, answers by ``study.responses``, and types the answers into the real terminal questionnaire
  (``study.survey.ask_questionnaire`` / ``ask_preference`` on a stream), so the survey's code path runs too.

Resuming: everything a participant did is in the database, so running the pilot again continues where it
stopped (the runner resumes each session at its first step not done; an attempt cut off is kept as
interrupted and repeated). The pilot's seed is stored at the first run and a different ``--seed`` for the
same database is refused. A database holding real participants is refused.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, fields
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from study.errors import UserError
from study.population_file import PopulationFile, response_model
from study.protocol import Questionnaire
from study.responses import (
    FEATURE_NAMES,
    HAND_SET_RESPONSES,
    Features,
    ResponseModel,
    TreatmentExperience,
    answer_treatment,
    draw_style,
    features,
    latent_scores,
    preferred_label,
    reference_time,
)
from study.simulated import (
    AttemptExperience,
    Population,
    SimulatedOperator,
    draw_params,
    plan_from_scene,
    practice_factor,
    stable_seed,
)
from study.storage import PILOT_EVENT  # the pilot's mark, which the default database search skips
from study.worlds.sim_settings import SimSettings, changed_values, default_settings, preset, settings_values

if TYPE_CHECKING:
    from study.protocol import Protocol
    from study.session import AttemptContext, Step
    from study.storage import StudyStore
    from study.survey import PreferenceAnswer, TerminalIO
    from study.worlds.gripper import GripperGeometry

T = TypeVar("T")

EXPERIENCE_EVENT = "simulated_experience"
ANSWER_EVENT = "simulated_answers"
LOCK_RETRY_S = 2.0
LOCKED = "locked"
MAX_PARTICIPANTS = 10_000  # a pilot plans a study; more is a typo (and fills the disk)
BYTES_PER_PARTICIPANT = 2_000_000  # a low estimate of one simulated session's database rows (trajectories)


@dataclass(frozen=True)
class PilotSummary:
    """What a pilot run did: participants in the database, how many finished their session, the files the
    analysis wrote, the export folder, seconds of wall time, and the headline: one line per hypothesis of the
    report (e.g. "H3: supported")."""

    participants: tuple[str, ...]
    completed: tuple[str, ...]
    analysis_files: tuple[Path, ...]
    export_dir: Path | None
    wall_s: float
    headline: tuple[str, ...] = ()


# ---------------------------------------------------------------------------------------------------------
# The simulated participant's parts inside a session
# ---------------------------------------------------------------------------------------------------------


class PilotOperator(SimulatedOperator):
    """A simulated operator that stores its experience of the attempt in the study database when it is closed
    (the runner closes the device at the end of every attempt, success, failure or interruption)."""

    def __init__(self, store: StudyStore, code: str, context: AttemptContext, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.store, self.code, self.context = store, code, context
        self._logged = False

    def close(self) -> None:
        super().close()
        if self._logged:
            return
        self._logged = True
        step = self.context.step
        self.store.log_event(
            self.code,
            EXPERIENCE_EVENT,
            {
                "step": step.key,
                "phase": step.phase,
                "task": step.task,
                "treatment": step.treatment,
                "attempt_number": self.context.attempt_number,
                "experience": self.experience().payload(),
            },
        )


def operator_factory(
    store: StudyStore, code: str, pilot_seed: int, speed_m_s: float, gripper: GripperGeometry,
    population: Population | None = None,
) -> Callable[[AttemptContext], PilotOperator]:
    """The runner's device factory for participant ``code``: a fresh ``PilotOperator`` per attempt, the same
    person (parameters from (pilot seed, code) under ``population``) every time, with noise keyed by the step
    and the try (an interrupted attempt's repeat gets the noise of the attempt it repeats); ``gripper``: the
    world's gripper, the one the participant sees. Its practice (``practice_factor``) counts the attempts it
    finished before this one, read from the store, so a resumed pilot practises as an uninterrupted one."""
    population = population or Population()
    params = draw_params(pilot_seed, code, population)
    seed = stable_seed("operator", pilot_seed, code)

    def factory(context: AttemptContext) -> PilotOperator:
        practised = params.practised(practice_factor(population, attempts_done(store, code), params.practice_scale))
        device = PilotOperator(store, code, context, params=practised, seed=seed, gripper=gripper,
                               speed_m_s=speed_m_s)
        scene = context.scene
        device.begin_attempt(plan_from_scene(scene), f"{context.step.key}/{context.try_number}",
                             table_height_m=float(scene.table.height))
        return device

    return factory


def attempts_done(store: StudyStore, code: str) -> int:
    """How many attempts participant ``code`` has finished in ``store`` (every task and phase, practice
    included; not the one running, nor interrupted ones: the repeat of an interrupted attempt is the same
    attempt), its practice so far."""
    return sum(1 for a in store.attempts(code) if a.outcome not in (None, "interrupted"))


def _treatment_experience(store: StudyStore, code: str, task: str, treatment: str) -> TreatmentExperience:
    """The treatment's attempts in the task (finished ones: interrupted attempts were repeated) pooled with the
    experiences the operator stored for them (the last one stored for each attempt number)."""
    experiences, times, outcomes = _treatment_attempts(store, code, task, treatment)
    return TreatmentExperience.combine(experiences, times, outcomes)


def _treatment_attempts(store: StudyStore, code: str, task: str, treatment: str
                        ) -> tuple[list[AttemptExperience], list[float], list[str]]:
    """(the experiences, completion times in s, outcomes) ``_treatment_experience`` pools: one time and outcome
    per finished attempt, and the experiences stored for the last as many attempt numbers (fewer where the
    pilot stored fewer)."""
    attempts = [
        a for a in store.attempts(code)
        if a.phase == "task" and a.task == task and a.treatment == treatment
        and a.outcome not in (None, "interrupted")
    ]  # fmt: skip
    by_number: dict[int, AttemptExperience] = {}
    for event in store.events(code):
        p = event.payload
        if event.kind == EXPERIENCE_EVENT and p.get("phase") == "task" and p.get("task") == task \
                and p.get("treatment") == treatment:
            by_number[int(p["attempt_number"])] = AttemptExperience(**p["experience"])
    experiences = [by_number[n] for n in sorted(by_number)][-len(attempts):] if attempts else []
    return experiences, [float(a.completion_time_s or 0.0) for a in attempts], [str(a.outcome) for a in attempts]


def stored_features(store: StudyStore, code: str, task: str, treatment: str,
                    stored: Mapping[str, float]) -> Features:
    """The ``Features`` of a stored ``simulated_answers`` event (``stored``: its "features") of participant
    ``code`` on ``treatment`` in ``task``. A pilot stored before ``robot_share`` existed lacks it: it is derived
    from the operator's stored experiences of the treatment's attempts exactly as the pilot computes it
    (``TreatmentExperience.assisted_fraction``: ticks with alpha > ``ASSISTED_ALPHA`` over all the attempts'
    ticks). UserError when a feature is missing and cannot be derived (no experience stored for each attempt)."""
    values = dict(stored)
    if "robot_share" not in values:
        experiences, _, outcomes = _treatment_attempts(store, code, task, treatment)
        if not outcomes or len(experiences) != len(outcomes):
            raise UserError(f"{code} {task} {treatment}: the stored answers have no robot_share and the pilot "
                            f"stored {len(experiences)} operator experiences for {len(outcomes)} finished "
                            "attempts to derive it from")
        values["robot_share"] = TreatmentExperience.combine(experiences, [], outcomes).assisted_fraction
    missing = [name for name in FEATURE_NAMES if name not in values]
    if missing:
        raise UserError(f"{code} {task} {treatment}: the stored answers lack the features {', '.join(missing)}")
    return Features(**{name: float(values[name]) for name in FEATURE_NAMES})


class SimulatedParticipant:
    """Answers the questionnaire and the preference question from what it experienced (``study.responses``),
    typing the answers into the real terminal survey."""

    def __init__(self, store: StudyStore, code: str, pilot_seed: int, responses: ResponseModel | None = None) -> None:
        self.store, self.code = store, code
        self.responses = responses or HAND_SET_RESPONSES
        self.style = draw_style(pilot_seed, code, self.responses)

    def _type_into(self, lines: Sequence[str], ask: Callable[[TerminalIO], T]) -> T:
        from study.survey import TerminalIO

        terminal = TerminalIO(stdin=io.StringIO("".join(f"{line}\n" for line in lines)), stdout=io.StringIO())
        return ask(terminal)

    def questionnaire(self, questionnaire: Questionnaire, label: str, step: Step) -> dict[str, int]:
        from study.survey import ask_questionnaire

        assert step.treatment is not None  # a questionnaire step is about one treatment
        exp = _treatment_experience(self.store, self.code, step.task, step.treatment)
        earlier = [
            _treatment_experience(self.store, self.code, step.task, t).total_time_s
            for t in step.treatments[: step.position]
        ]
        feat = features(exp, reference_time(earlier))
        latents = latent_scores(feat, self.responses)
        answers = answer_treatment(latents, self.style, questionnaire, step.task, step.treatment, self.responses)
        typed = self._type_into([str(answers[i]) for i in questionnaire.item_ids] + ["y"],
                                lambda t: ask_questionnaire(t, questionnaire, label))
        if typed != answers:
            raise RuntimeError(f"the survey stored {typed} for {self.code}, not the simulated answers {answers}")
        self.store.log_event(self.code, ANSWER_EVENT, {
            "step": step.key, "features": feat.as_dict(), "latent": latents, "answers": answers,
        })  # fmt: skip
        return typed

    def preference(self, question: str, labels: Sequence[str], step: Step) -> PreferenceAnswer:
        from study.survey import ask_preference

        stored = self.store.answers(self.code)
        answers = [{a.item: a.value for a in stored if a.task == step.task and a.treatment == treatment}
                   for treatment in step.treatments]
        choice = preferred_label(answers, labels, self.store.protocol.questionnaire)
        answer = self._type_into([choice, "", "y"], lambda t: ask_preference(t, question, labels))
        if answer.choice != choice:
            raise RuntimeError(f"the survey stored preference {answer.choice} for {self.code}, not {choice}")
        return answer


# ---------------------------------------------------------------------------------------------------------
# Workers
# ---------------------------------------------------------------------------------------------------------


def redirect_output(log_path: str) -> None:
    """Send this process's own output (PyBullet and EGL print from C) to ``log_path``, so the parent's progress
    bar stays readable; results and errors come back through the futures."""
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)


def _quiet_worker(log_path: str, parent_pid: int) -> None:
    """Worker initialiser: end with the pilot's main process (even when it is killed: no worker runs on
    forever), take SIGTERM as Ctrl-C (the arm stops, the attempt is kept as interrupted), and send the process's
    output to the log file."""
    from study.signals import end_with_parent

    end_with_parent(parent_pid)
    redirect_output(log_path)


def run_participant(db_path: str, code: str, pilot_seed: int) -> tuple[str, str, int, int]:
    """Run (or resume) simulated participant ``code``'s whole session in this process.

    Returns (code, how it ended, steps done, steps in all); "locked" when another process holds the
    participant (a pilot killed a moment ago whose worker is still finishing).
    """
    from study.session import AutoExperimenter, run_session
    from study.storage import ParticipantLocked, StudyStore
    from study.survey import TerminalIO
    from study.worlds.from_protocol import simulated_world
    from study.worlds.pybullet_world import PyBulletWorld  # its gripper is the one the operator is given

    with StudyStore.open(db_path) as store:
        if store.running(code) is not None:
            return code, LOCKED, 0, 0
        protocol = store.protocol
        population = pilot_population(store)

        settings = pilot_world_settings(store)

        def world_factory(p: Protocol) -> PyBulletWorld:
            return simulated_world(p, seed=stable_seed("world", pilot_seed, code) % (2**31), settings=settings)

        with open(os.devnull, "w") as sink:
            terminal = TerminalIO(stdin=io.StringIO(""), stdout=sink)
            try:
                outcome = run_session(
                    store, code, world_factory,
                    operator_factory(store, code, pilot_seed, protocol.speed_m_s, PyBulletWorld.gripper, population),
                    terminal, experimenter=AutoExperimenter(),
                    participant=SimulatedParticipant(store, code, pilot_seed, pilot_responses(store)),
                )  # fmt: skip
            except ParticipantLocked:
                return code, LOCKED, 0, 0
    from study.signals import orphaned

    if orphaned():  # the pilot was killed: the attempt is stored as interrupted, nobody waits for the result
        os._exit(0)
    return code, outcome.end.value, outcome.steps_done, outcome.steps_total


@dataclass(frozen=True)
class ParticipantJob:
    """One simulated participant's session to run (or resume): the pilot database, the code, the pilot seed."""

    db_path: str
    code: str
    seed: int


def worker_pool(jobs: int, log_path: Path) -> ProcessPoolExecutor:
    """``jobs`` worker processes for ``run_participant``, each a clean interpreter (spawned: no physics server
    or EGL state copied) whose output goes to ``log_path``."""
    return ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"), initializer=_quiet_worker,
                               initargs=(str(log_path), os.getpid()))


def run_participants(
    submit: Callable[[ParticipantJob], Future[Any]],
    jobs: Sequence[ParticipantJob],
    capacity: Callable[[], int],
    log_path: Path | str,
    *,
    on_done: Callable[[ParticipantJob], None] | None = None,
    on_tick: Callable[[], None] | None = None,
) -> None:
    """Run every job's session to its end through ``submit`` (a process pool's or a Dask executor's: it
    returns a future of ``run_participant``'s result), at most ``capacity()`` at a time (read at every tick:
    a cluster's worker count changes).

    A participant held by another process (a pilot killed a moment ago whose worker is still finishing) is
    tried again after ``LOCK_RETRY_S``. ``on_done(job)`` after each completed session; ``on_tick()`` about
    twice a second. A session that ends otherwise (stopped, aborted) raises UserError naming ``log_path``; any
    exception cancels the futures not started and is re-raised.
    """
    pending: dict[Future[Any], ParticipantJob] = {}
    retry_at: dict[ParticipantJob, float] = {}
    queue = list(jobs)
    try:
        while queue or pending or retry_at:
            now = time.monotonic()
            for job, when in list(retry_at.items()):
                if when <= now:
                    queue.append(job)
                    del retry_at[job]
            limit = max(1, capacity())
            while queue and len(pending) < limit:
                job = queue.pop(0)
                pending[submit(job)] = job
            if pending:
                finished, _ = wait(list(pending), timeout=0.5, return_when=FIRST_COMPLETED)
            else:
                time.sleep(0.2)
                finished = set()
            for future in finished:
                job = pending.pop(future)
                _, end, done, total = future.result()
                if end == LOCKED:
                    retry_at[job] = time.monotonic() + LOCK_RETRY_S
                elif end == "completed":
                    if on_done is not None:
                        on_done(job)
                else:
                    raise UserError(f"simulated participant {job.code} of {job.db_path}: the session ended {end} "
                                    f"after {done} of {total} steps; see {log_path}")
            if on_tick is not None:
                on_tick()
    except BaseException:
        for future in pending:
            future.cancel()
        raise


# ---------------------------------------------------------------------------------------------------------
# The pilot
# ---------------------------------------------------------------------------------------------------------


def _population_payload(population: Population) -> dict[str, float]:
    return {f.name: getattr(population, f.name) for f in fields(population)}


def _pilot_event(store: StudyStore) -> dict[str, Any] | None:
    for event in store.events():
        if event.kind == PILOT_EVENT:
            return dict(event.payload)
    return None


def pilot_population(store: StudyStore) -> Population:
    """The operator population the pilot in ``store`` was started with (``prepare_pilot``); the default
    population for a pilot that stored none (started before populations could be chosen)."""
    payload = _pilot_event(store)
    if payload is None:
        return Population()
    return Population.from_mapping(payload.get("population", {}), str(store.path))


def pilot_responses(store: StudyStore) -> ResponseModel:
    """The response model the pilot in ``store`` was started with (``prepare_pilot``): the stored ``[responses]``
    table read by ``study.population_file.response_model``; the hand-set one for a pilot that stored none (the
    hand-set model, or started before response models could be chosen)."""
    payload = _pilot_event(store)
    if payload is None or payload.get("responses") is None:
        return HAND_SET_RESPONSES
    return response_model(payload["responses"], str(store.path))


def pilot_world_settings(store: StudyStore) -> SimSettings:
    """The world settings the pilot in ``store`` was started with (``prepare_pilot``), which every worker builds
    its world from, wherever it runs; ``default_settings()`` for a pilot started before they were stored."""
    payload = _pilot_event(store)
    name = None if payload is None else payload.get("world_settings")
    return default_settings() if name is None else preset(str(name), f"{store.path}: the stored world settings")


def pilot_population_file(store: StudyStore) -> dict[str, Any] | None:
    """What the pilot in ``store`` stored of its population file (``PopulationFile.record``: path, SHA-256,
    source), None when it was started without one."""
    payload = _pilot_event(store)
    return None if payload is None else payload.get("population_file")


def check_pilot_settings(store: StudyStore, seed: int, population: Population,
                         population_file: PopulationFile | None,
                         responses: ResponseModel | None = None, world: SimSettings | None = None) -> bool:
    """Whether the pilot in ``store`` has stored its settings (``prepare_pilot``); UserError when it was started
    with another seed, population, response model (``responses``; default the file's, else the hand-set one:
    the participants would change mid-way) or world settings (``world``; default ``default_settings()``: the
    attempts would change world mid-way). Another file with the same population and response model is the
    same people: accepted (the first file stays recorded)."""
    responses = responses_of(population_file, responses)
    world = default_settings() if world is None else world
    payload = _pilot_event(store)
    if payload is None:
        return False
    stored_world = payload.get("world_settings")
    if stored_world is not None and stored_world != world.name:
        raise UserError(
            f"{store.path}: this pilot was started in the {stored_world!r} world settings, not {world.name!r}; run "
            f"it again with --world-settings {stored_world} to continue, or pass another --db for a new pilot"
        )
    stored_values = payload.get("world_values")
    # FULL (c397e18's world) does not change; a preset that can must be the one the pilot started in.
    if stored_world is not None and world.name != "full":
        changed = ["the values were not stored then"] if stored_values is None else changed_values(stored_values,
                                                                                                 world)
        if changed:
            raise UserError(f"{store.path}: this pilot was started in the {world.name!r} world settings as they "
                            f"were then ({'; '.join(changed)}); its attempts would change world mid-way: pass "
                            f"another --db for a new pilot, or remove this one")
    stored = int(payload.get("seed", seed))
    if stored != seed:
        raise UserError(
            f"{store.path}: this pilot was started with --seed {stored}; run it again with --seed {stored} "
            f"to continue, or pass another --db for a new pilot"
        )
    before = pilot_population(store)
    file = (payload.get("population_file") or {}).get("path")
    started_with = "" if file is None else f" (from {file})"
    if before != population:
        changed = [f"{k}: {v:g} -> {getattr(population, k):g}"
                   for k, v in _population_payload(before).items() if getattr(population, k) != v]
        raise UserError(f"{store.path}: this pilot was started with another operator population{started_with} "
                        f"({'; '.join(changed)}); pass another database for a new pilot")
    if pilot_responses(store) != responses:
        raise UserError(f"{store.path}: this pilot was started with another response model{started_with}; pass "
                        f"another database for a new pilot")
    return True


def responses_of(population_file: PopulationFile | None, responses: ResponseModel | None = None) -> ResponseModel:
    """The response model a pilot answers with: ``responses`` when given, else the population file's, else the
    hand-set one."""
    if responses is not None:
        return responses
    if population_file is not None and population_file.responses is not None:
        return population_file.responses
    return HAND_SET_RESPONSES


def _pilot_settings(store: StudyStore, seed: int, population: Population,
                    population_file: PopulationFile | None, responses: ResponseModel | None,
                    world: SimSettings) -> None:
    """Store the seed, the population, where it came from, the response model and the world settings' name at
    the first run; refuse others later (``check_pilot_settings``). The hand-set response model is stored as no
    table."""
    if check_pilot_settings(store, seed, population, population_file, responses, world):
        return
    record: dict[str, Any] = {"seed": seed, "population": _population_payload(population),
                              "world_settings": world.name, "world_values": settings_values(world)}
    if population_file is not None:
        record["population_file"] = population_file.record()
    model = responses_of(population_file, responses)
    if model != HAND_SET_RESPONSES:
        record["responses"] = model.to_mapping()
    store.log_event(None, PILOT_EVENT, record)


def prepare_pilot(
    db_path: Path, protocol_path: Path, participants: int, seed: int,
    population: Population | None = None, population_file: PopulationFile | None = None,
    responses: ResponseModel | None = None, world: SimSettings | None = None,
) -> list[str]:
    """Create (or open) the pilot's database and enroll simulated participants up to ``participants``.

    The seed and the operator ``population`` (default: ``Population()``, the hand-set population) are stored
    with the pilot, so its database says who ran; with ``population_file`` (the file the population came from,
    or the base a sweep cell's factors overrode) also the file's path, SHA-256 and source. The ``responses``
    model of the answers (default: the population file's, else ``HAND_SET_RESPONSES``) is stored too, so a
    resumed pilot answers as it began, and so is the name of the ``world`` settings (default
    ``default_settings()``), which ``run_participant`` builds every participant's world from. Returns every
    participant's code in enrollment order. Refuses (UserError, nothing written) a database holding real
    participants or started with another seed, population, response model or world settings, and a count below 1.
    """
    from study.protocol import load_protocol
    from study.storage import StudyStore

    check_participant_count(participants, db_path)
    if db_path.exists():
        store = StudyStore.open(db_path, protocol_path)
    else:
        store = StudyStore.create(db_path, load_protocol(protocol_path))
    with store:
        real = [p.code for p in store.participants() if not p.simulated]
        if real:
            raise UserError(
                f"{db_path}: holds real participants ({', '.join(real[:3])}{'...' if len(real) > 3 else ''}); "
                f"pilot into a database of its own with --db"
            )
        _pilot_settings(store, seed, population or Population(), population_file, responses,
                        default_settings() if world is None else world)
        while len(store.participants()) < participants:
            store.enroll(None, simulated=True)
        return [p.code for p in store.participants()]


def check_participant_count(participants: int, db_path: Path) -> None:
    """Refuse (UserError) a count below 1 or above ``MAX_PARTICIPANTS``, and one whose data would not fit on
    the disk holding ``db_path`` (at ``BYTES_PER_PARTICIPANT`` each, a low estimate)."""
    if not 1 <= participants <= MAX_PARTICIPANTS:
        raise UserError(f"--participants: expected a whole number from 1 to {MAX_PARTICIPANTS:,}, got {participants}")
    folder = next((p for p in (db_path.parent, *db_path.parents) if p.is_dir()), Path("."))
    free = shutil.disk_usage(folder).free
    need = participants * BYTES_PER_PARTICIPANT
    if need > free:
        raise UserError(f"--participants {participants}: needs about {need / 1e9:.1f} GB for the pilot's data, "
                        f"but {folder} has {free / 1e9:.1f} GB free; run fewer participants or free some space")


def _steps_done(store: StudyStore, codes: Sequence[str]) -> tuple[int, int]:
    done = total = 0
    for code in codes:
        progress = store.progress(code)
        done += progress.steps_done
        total += progress.steps_total
    return done, total


def run_pilot(
    participants: int,
    protocol_path: Path | str,
    db_path: Path | str,
    out_dir: Path | str,
    *,
    seed: int = 0,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    analyze: bool = True,
    population_file: PopulationFile | None = None,
    responses: ResponseModel | None = None,
    world: SimSettings | None = None,
) -> PilotSummary:
    """Enroll, run and analyse a pilot (see the module docstring).

    participants: how many simulated participants the database should hold. jobs: worker processes (default:
    every core). progress(steps_done, steps_total): called about twice a second. analyze: export and analyse
    into ``out_dir`` at the end (skipped when not every participant finished). population_file: the population
    and response model to run (``study.population_file``); default the hand-set population, ``Population()``.
    responses: a response model instead of the file's (default: the file's, else ``HAND_SET_RESPONSES``).
    world: the world settings (``study.worlds.sim_settings``; default ``default_settings()``), stored with the
    pilot and used by every worker. Raises UserError on bad input;
    a KeyboardInterrupt stops the workers (each stops its arm and keeps its attempt as interrupted) and is
    re-raised: run again to continue.
    """
    from study.storage import StudyStore

    started = time.perf_counter()
    db_path, out_dir, protocol_path = Path(db_path), Path(out_dir), Path(protocol_path)
    jobs = max(1, int(jobs or os.cpu_count() or 1))
    if analyze:
        from study.outputs import claim

        # Refused now, not after an hour of sessions: a folder holding files the analysis did not write.
        claim(out_dir, "analysis", "--out")
        claim(out_dir / "export", "export", "--out")
    codes = prepare_pilot(db_path, protocol_path, participants, seed,
                          None if population_file is None else population_file.population, population_file,
                          responses, world)
    log_path = db_path.with_name(f"{db_path.stem}-workers.log")
    with StudyStore.open(db_path, verify=False) as store:
        todo = [c for c in codes if store.progress(c).steps_done < store.progress(c).steps_total]
        completed: set[str] = set(codes) - set(todo)
        pool = worker_pool(jobs, log_path)
        try:
            run_participants(
                lambda job: pool.submit(run_participant, job.db_path, job.code, job.seed),
                [ParticipantJob(str(db_path), code, seed) for code in todo], lambda: jobs, log_path,
                on_done=lambda job: completed.add(job.code),
                on_tick=None if progress is None else lambda: progress(*_steps_done(store, codes)),
            )
        except BaseException:
            # A SIGTERM reaches this process only (Ctrl-C at a terminal reaches the workers too): pass it on, so
            # every worker stops its arm and keeps its attempt as interrupted now, not after its session.
            for process in list(getattr(pool, "_processes", {}).values()):
                with contextlib.suppress(OSError):
                    process.terminate()
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
    files: tuple[Path, ...] = ()
    export_dir = None
    headline: tuple[str, ...] = ()
    if analyze and completed == set(codes):
        files, export_dir, headline = analyse_pilot(db_path, out_dir)
    return PilotSummary(tuple(codes), tuple(sorted(completed)), files, export_dir, time.perf_counter() - started,
                        headline)


def analyse_pilot(db_path: Path, out_dir: Path) -> tuple[tuple[Path, ...], Path, tuple[str, ...]]:
    """Export the pilot's database (psych-DS, under ``out_dir/export``) and run the analysis on it into
    ``out_dir``. Returns (the analysis's files, the export folder, one "H<n>: <verdict>" line per hypothesis)."""
    from analysis.pipeline import run_analysis
    from study.export import export_study

    export_dir = export_study(db_path, out_dir / "export")
    written, _, hypotheses = run_analysis(db_path, out_dir)
    headline = tuple(f"{h.code}: {h.verdict}" for h in hypotheses)
    return tuple(written), Path(export_dir), headline


def check_pilot_database(db_path: Path | str) -> list[str]:
    """Problems with a finished pilot's database (empty when sound): SQLite's integrity check, participants not
    simulated or with steps left, attempts never finished, and answers or preferences stored twice."""
    import sqlite3

    problems: list[str] = []
    conn = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
    try:
        result = conn.execute("PRAGMA integrity_check").fetchone()[0]
        if result != "ok":
            problems.append(f"integrity_check: {result}")
        for (code,) in conn.execute("SELECT code FROM participants WHERE simulated = 0"):
            problems.append(f"{code}: not marked simulated")
        for (count,) in conn.execute("SELECT count(*) FROM attempts WHERE outcome IS NULL"):
            if count:
                problems.append(f"{count} attempt(s) never finished")
        dup = conn.execute(
            "SELECT code, task, treatment, item, count(*) FROM answers GROUP BY 1, 2, 3, 4 HAVING count(*) > 1"
        ).fetchall()
        problems += [f"{r[0]} {r[1]} {r[2]} {r[3]}: answered {r[4]} times" for r in dup]
        dup = conn.execute("SELECT code, task, count(*) FROM preferences GROUP BY 1, 2 HAVING count(*) > 1").fetchall()
        problems += [f"{r[0]} {r[1]}: {r[2]} preferences" for r in dup]
    finally:
        conn.close()
    from study.storage import StudyStore

    with StudyStore.open(db_path, verify=False) as store:
        for p in store.participants():
            prog = store.progress(p.code)
            if prog.steps_done < prog.steps_total:
                problems.append(f"{p.code}: {prog.steps_done} of {prog.steps_total} steps done")
    return problems


def default_paths(protocol_path: Path | str) -> tuple[Path, Path]:
    """The default database and output folder for a pilot of ``protocol_path``: data/<study>_pilot.db and
    data/<study>_pilot/ (a study's own database is data/<study>.db; a pilot never writes into it)."""
    from study.protocol import load_protocol

    study_id = load_protocol(protocol_path).study_id
    return Path("data") / f"{study_id}_pilot.db", Path("data") / f"{study_id}_pilot"


__all__ = [
    "ParticipantJob",
    "PilotOperator",
    "PilotSummary",
    "SimulatedParticipant",
    "analyse_pilot",
    "attempts_done",
    "check_pilot_database",
    "check_pilot_settings",
    "default_paths",
    "operator_factory",
    "pilot_population",
    "pilot_population_file",
    "pilot_responses",
    "prepare_pilot",
    "run_participant",
    "run_participants",
    "run_pilot",
    "worker_pool",
]

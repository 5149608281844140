"""The session runner (design 3.3): one participant's practice, tasks, treatments, questionnaires, preferences.

A session is a fixed list of steps (``Protocol.step_keys``)::

    practice/1 ... practice/<n>                              practice tasks, in protocol order
    task/<task>/<treatment>/attempt                          per treatment, in the participant's stored order
    task/<task>/<treatment>/questionnaire
    task/<task>/preference                                   after the task's last treatment

Each step is recorded done in the study database (``StudyStore.record_step_done``) the moment it is over, and
the position in the session is derived from the stored steps alone: a restarted ``run`` begins at the first
step not done (jsPsych's resume by replay; nothing kept only in memory). An attempt step is over when an
attempt succeeded or when the experimenter accepts a failure (or the attempts allowed are used up); every
attempt is kept, with its outcome (the analysis uses the successful one). An attempt that a crash cut off is
marked ``interrupted`` when the session restarts (``StudyStore.mark_interrupted_attempts``) and the step
runs again. Two processes can never run the same participant: the whole session holds ``StudyStore.lock``.

The experimenter drives it from the same input stream as the participant (so a pipe can script a whole
session): before each attempt ``Enter``/``s`` starts, ``n`` adds a note, ``q`` stops the session (resume later
with the same command), ``a`` aborts this participant; after a failed attempt ``r`` re-attempts and ``m``
marks it failed and moves on. Ctrl-C during an attempt, an unplugged controller or a hardware interruption (an arm
fault, the emergency stop, a lost link or camera: ``study.worlds.base.WorldInterrupted``) stops the arm, keeps the
attempt as ``interrupted``, tells the experimenter what to do and ends the session cleanly (resumable). Everything
on screen names treatments only by their blinded labels.

``run_session`` is what ``vosa-study run`` and the pilot call; the world, the input devices, the
experimenter's decisions and the participant's answers are injected.
"""

from __future__ import annotations

import dataclasses
import enum
import time
import typing
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from study.design import blinded_label, roman
from study.errors import UserError
from study.inputs.base import InputDevice
from study.scenes import scene_perception_config
from study.survey import PreferenceAnswer, TerminalIO, ask_preference, ask_questionnaire
from study.trial import DISCONNECTED, INTERRUPTED, AttemptResult, StatusDisplay, run_attempt
from study.worlds.base import World
from vosa.assistance import AssistancePolicy
from vosa.joystick import XBOX360_LAYOUT, JoystickMapper

if TYPE_CHECKING:
    from study.protocol import Protocol, Questionnaire, Task
    from study.scenes import Scene
    from study.storage import StudyStore, TrajectoryWriter
    from vosa.counting import ObjectCounter

ABORTED_STEP = "session/aborted"


class StepKind(enum.Enum):
    ATTEMPT = "attempt"
    QUESTIONNAIRE = "questionnaire"
    PREFERENCE = "preference"


@dataclass(frozen=True)
class Step:
    """One step of a session.

    key: the step key stored when it is done. phase: "practice" | "task". task: the task (or practice task)
    name; treatment: the treatment's name (None for a preference); position: 0-based position of the
    treatment in the participant's order for the task (practice: the practice index). label: what the
    participant sees ("Treatment II", "Practice 1 of 4"). time_limit_s, max_attempts: from the protocol.
    """

    key: str
    kind: StepKind
    phase: str
    task: str
    treatment: str | None
    position: int
    label: str
    time_limit_s: float = 0.0
    max_attempts: int = 1
    treatments: tuple[str, ...] = ()
    task_index: int = 0
    task_count: int = 0


def session_steps(protocol: Protocol, allocation: Mapping[str, Sequence[str]]) -> list[Step]:
    """Every step of a participant's session in order; keys match ``Protocol.step_keys(allocation)``."""
    steps: list[Step] = []
    n_practice = len(protocol.practice)
    for i, practice in enumerate(protocol.practice, start=1):
        steps.append(
            Step(f"practice/{i}", StepKind.ATTEMPT, "practice", practice.name, practice.treatment, i - 1,
                 f"Practice {i} of {n_practice}", practice.time_limit_s, practice.max_attempts)
        )  # fmt: skip
    n_tasks = len(protocol.tasks)
    for k, task in enumerate(protocol.tasks):
        order = tuple(allocation[task.name])
        for position, treatment in enumerate(order):
            label = blinded_label(position)
            for kind in (StepKind.ATTEMPT, StepKind.QUESTIONNAIRE):
                steps.append(
                    Step(f"task/{task.name}/{treatment}/{kind.value}", kind, "task", task.name, treatment, position,
                         label, task.time_limit_s, task.max_attempts, order, task_index=k, task_count=n_tasks)
                )  # fmt: skip
        steps.append(
            Step(f"task/{task.name}/preference", StepKind.PREFERENCE, "task", task.name, None, len(order),
                 "preference", treatments=order, task_index=k, task_count=n_tasks)
        )  # fmt: skip
    return steps


@dataclass(frozen=True)
class AttemptContext:
    """What a device factory (or the pilot's operator) may know about the attempt about to run.

    code: the participant. step: the step. attempt_number: 1-based among this step's attempts. scene: the
    task's ``study.scenes.Scene``. world: the world the attempt runs in. seed: the world's reset seed.
    try_number: 1-based among this step's attempts that were not interrupted, this one included: the repeat of
    an interrupted attempt has the try number (and the seed) of the attempt it repeats, so a resumed session
    replays it as it would have run.
    """

    code: str
    step: Step
    attempt_number: int
    scene: Scene
    world: World
    seed: int
    try_number: int


class Decision(enum.Enum):
    START = "start"
    RETRY = "retry"
    ACCEPT_FAILURE = "accept"
    STOP = "stop"
    ABORT = "abort"


class Experimenter(typing.Protocol):
    """The experimenter's decisions; ``TerminalExperimenter`` asks at the terminal, the pilot decides itself."""

    def before_attempt(self, step: Step, attempt_number: int, interrupted: int = 0) -> Decision:
        """START, STOP (end the session, resumable) or ABORT (this participant). attempt_number: this attempt
        among those that count against ``step.max_attempts`` (from 1); interrupted: the step's attempts cut
        off so far (they do not count)."""
        ...

    def after_failure(self, step: Step, result: AttemptResult, can_retry: bool) -> Decision:
        """RETRY (only when ``can_retry``), ACCEPT_FAILURE, STOP or ABORT."""
        ...


class Participant(typing.Protocol):
    """The participant's answers; ``TerminalParticipant`` asks at the terminal."""

    def questionnaire(self, questionnaire: Questionnaire, label: str, step: Step) -> dict[str, int]: ...

    def preference(self, question: str, labels: Sequence[str], step: Step) -> PreferenceAnswer: ...


class TerminalExperimenter:
    """The experimenter's prompts on a ``TerminalIO``; notes go to the store as events when typed."""

    def __init__(self, io: TerminalIO, add_note: Callable[[str, Step], None]) -> None:
        self.io = io
        self.add_note = add_note

    def _note(self, step: Step) -> None:
        text = self.io.ask("  note (one line): ").strip()
        text = "".join(ch for ch in text if ch.isprintable())
        if text:
            self.add_note(text, step)
            self.io.say("  note saved")
        else:
            self.io.say("  empty note: nothing saved")

    def _confirm_abort(self) -> bool:
        answer = self.io.ask("  abort this participant for good? type yes to confirm: ").strip().lower()
        if answer == "yes":
            self.io.say("  aborting: this participant's session ends for good (the data so far are kept)")
            return True
        self.io.say("  not aborted: the session goes on")
        return False

    def _choose(self, step: Step, prompt: str, own: Mapping[str, Decision], hint: str) -> Decision:
        """Ask until a choice: ``own`` maps this prompt's keys to decisions; n (note), q (stop) and a (abort,
        confirmed) are common to every prompt; anything else is re-asked with ``hint``."""
        while True:
            choice = self.io.ask(prompt).strip().lower()
            if choice in own and not (choice == "" and self.io.keys_only):  # a stray key is not Enter
                return own[choice]
            if choice == "n":
                self._note(step)
            elif choice == "q":
                return Decision.STOP
            elif choice == "a":
                if self._confirm_abort():
                    return Decision.ABORT
            else:
                self.io.say(f"  please type {hint}")

    def before_attempt(self, step: Step, attempt_number: int, interrupted: int = 0) -> Decision:
        cut = f", {interrupted} interrupted" if interrupted else ""
        prompt = (f"[experimenter] {step.label}, attempt {attempt_number} of {step.max_attempts}{cut}: "
                  "Enter/s = start, n = note, q = stop session, a = abort participant: ")
        start = {"": Decision.START, "s": Decision.START, "start": Decision.START}
        return self._choose(step, prompt, start, "Enter (or s), n, q or a")

    def after_failure(self, step: Step, result: AttemptResult, can_retry: bool) -> Decision:
        if not can_retry:
            self.io.say("  no attempts left for this step")
        retry = "r = re-attempt, " if can_retry else ""
        own = {"m": Decision.ACCEPT_FAILURE} | ({"r": Decision.RETRY} if can_retry else {})
        return self._choose(step, f"[experimenter] {retry}m = mark failed and go on, n = note, q = stop, a = abort: ",
                            own, f"{'r, ' if can_retry else ''}m, n, q or a")


def terminal_experimenter(store: StudyStore, code: str, io: TerminalIO) -> TerminalExperimenter:
    """The experimenter at the terminal ``io``, who keeps notes as events of participant ``code``."""
    return TerminalExperimenter(io, lambda text, step: _note(store, code, text, step))


class AutoExperimenter:
    """Starts every attempt and re-attempts a failure while attempts are left (the pilot's experimenter)."""

    def before_attempt(self, step: Step, attempt_number: int, interrupted: int = 0) -> Decision:
        return Decision.START

    def after_failure(self, step: Step, result: AttemptResult, can_retry: bool) -> Decision:
        return Decision.RETRY if can_retry else Decision.ACCEPT_FAILURE


class TerminalParticipant:
    """The participant answers at the terminal (``study.survey``)."""

    def __init__(self, io: TerminalIO, comment_prompt: str = "") -> None:
        self.io = io
        self.comment_prompt = comment_prompt

    def questionnaire(self, questionnaire: Questionnaire, label: str, step: Step) -> dict[str, int]:
        return ask_questionnaire(self.io, questionnaire, label)

    def preference(self, question: str, labels: Sequence[str], step: Step) -> PreferenceAnswer:
        return ask_preference(self.io, question, labels, self.comment_prompt)


class SessionEnd(enum.Enum):
    COMPLETED = "completed"
    STOPPED = "stopped"  # by the experimenter (q): resumable
    INTERRUPTED = "interrupted"  # Ctrl-C: resumable
    ABORTED = "aborted"


@dataclass
class SessionOutcome:
    """How the session ended and what it ran; ``interrupted``: attempts found cut off at the start."""

    end: SessionEnd
    code: str
    steps_done: int
    steps_total: int
    attempts: list[AttemptResult] = field(default_factory=list)
    interrupted: list[int] = field(default_factory=list)


class _Stop(Exception):
    def __init__(self, end: SessionEnd) -> None:
        self.end = end


def attempt_seed(code: str, step_key: str, attempt_number: int) -> int:
    """A stable world seed per (participant, step, attempt): re-running a session lays out the same scenes."""
    return zlib.crc32(f"{code}|{step_key}|{attempt_number}".encode())


def build_policy(protocol: Protocol, treatment: str, scene: Scene) -> AssistancePolicy:
    """The assistance policy for ``treatment`` in ``scene``, from the protocol (vosa.assistance.make_policy).

    SAG gets the scene's oracle object list; SAG and VOSA get the placement intents (and the scene's
    ``placement_lift_m`` rule); VOSA gets the protocol's object counter and a perception config cropped to
    the scene's workspace.
    """
    from vosa.assistance import make_policy

    kind = protocol.treatment(treatment).kind
    config = protocol.assistance_config(treatment)
    if scene.placement_lift_m is not None:
        # The scene's placement-height rule: at a grasp, placement goals' z = grasp z + lift.
        config = dataclasses.replace(config, grasp_placement_lift_m=float(scene.placement_lift_m))
    perception = None
    counter: ObjectCounter | None = None
    if kind == "vosa":
        from vosa.counting import make_counter

        perception = scene_perception_config(scene, protocol.perception_config())
        if protocol.counter.kind == "yolo":
            from vosa.yolo import WeightsError, YoloUnavailableError

            try:
                counter = make_counter("yolo", weights_path=str(protocol.counter.weights))
            except (WeightsError, YoloUnavailableError) as exc:
                raise UserError(f"protocol counter.weights: {exc}") from None
        else:
            counter = make_counter(protocol.counter.kind)
    return make_policy(
        kind,
        config,
        oracle_goals=scene.oracle_goals,
        placement_intents=scene.placement_intents,
        has_placing=scene.has_placing,
        perception=perception,
        counter=counter,
    )


def protocol_mapper(protocol: Protocol) -> JoystickMapper:
    """The Xbox 360 mapping with the protocol's ``normalise_input`` (unit-length stick vector or raw deflection)."""
    layout = dataclasses.replace(XBOX360_LAYOUT, normalise=bool(protocol.assistance.normalise_input))
    return JoystickMapper(layout)


DeviceFactory = Callable[[AttemptContext], InputDevice]
WorldFactory = Callable[["Protocol"], World]
DisplayFactory = Callable[[], StatusDisplay | None]
PolicyFactory = Callable[["Protocol", str, "Scene"], AssistancePolicy]
SceneLoader = Callable[["Task"], "Scene"]


def run_session(
    store: StudyStore,
    code: str,
    world_factory: WorldFactory,
    device_factory: DeviceFactory,
    io: TerminalIO,
    *,
    experimenter: Experimenter | None = None,
    participant: Participant | None = None,
    display_factory: DisplayFactory | None = None,
    policy_factory: PolicyFactory | None = None,
    scene_loader: SceneLoader | None = None,
) -> SessionOutcome:
    """Run (or resume) participant ``code``'s session to its end, a stop, or an abort.

    store: an open ``study.storage.StudyStore``; its protocol rules the session. world_factory(protocol):
    builds the world once for the session (closed at the end). device_factory(context): a fresh input device
    per attempt (opened and closed here). io: the terminal the experimenter and the participant use.
    experimenter / participant: default to the terminal ones on ``io``. display_factory: a live status per
    attempt (None: no live status). policy_factory(protocol, treatment, scene): default ``build_policy``.
    scene_loader(task_or_practice): default ``protocol.scene_for`` (the scene text frozen with the protocol).
    Raises ``UserError`` when the participant is unknown, aborted, or locked by another process.
    """
    protocol = store.protocol
    # Scenes come from the text frozen with the protocol (hashed when the study was opened), never from disk
    # at the task's start: a scene file edited while the session waits at a prompt is not used.
    scene_loader = scene_loader or protocol.scene_for
    with store.lock(code):
        allocation = store.allocation(code)
        steps = session_steps(protocol, allocation)
        done = set(store.completed_steps(code))
        if ABORTED_STEP in done:
            raise UserError(f"{code} was aborted; enroll a new participant code to run someone else")
        interrupted = list(store.mark_interrupted_attempts(code))
        outcome = SessionOutcome(SessionEnd.COMPLETED, code, sum(s.key in done for s in steps), len(steps))
        outcome.interrupted = interrupted
        if interrupted:
            io.say(f"{len(interrupted)} attempt(s) cut off last time are kept as interrupted and will be repeated")
        remaining = [s for s in steps if s.key not in done]
        if not remaining:
            io.say(f"{code} has finished every step of the session")
            return outcome
        first = remaining[0]
        resumed = len(done) > 0
        attempt_steps = _attempt_steps(protocol, remaining, scene_loader)
        session = _Session(
            store, code, protocol, io,
            experimenter or terminal_experimenter(store, code, io),
            participant or TerminalParticipant(io), device_factory, display_factory, policy_factory or build_policy,
            outcome,
        )  # fmt: skip
        if attempt_steps:
            # Built before the session is logged as started: a world that cannot start (no arm address, no
            # connection) ends the command with nothing recorded.
            session.world = world_factory(protocol)
        try:
            store.log_event(code, "session_start", {"resumed": resumed, "step": first.key})
        except BaseException:
            if session.world is not None:
                session.world.close()
            raise
        io.say(f"{'Resuming' if resumed else 'Starting'} session {code}: {len(steps) - len(remaining)} of "
               f"{len(steps)} steps done; next: {_describe(first)}")  # fmt: skip
        try:
            for step in remaining:
                if step.kind is StepKind.ATTEMPT:
                    if session.world is None:
                        session.world = world_factory(protocol)
                    _run_attempt_step(session, attempt_steps[step.key])
                elif step.kind is StepKind.QUESTIONNAIRE:
                    _questionnaire_step(session, step)
                else:
                    _preference_step(session, step)
                outcome.steps_done += 1
        except _Stop as stop:
            outcome.end = stop.end
        except KeyboardInterrupt:
            outcome.end = SessionEnd.INTERRUPTED
        finally:
            if session.world is not None:
                session.world.close()
        _say_session_end(store, io, outcome)
        return outcome


@dataclass(frozen=True)
class TaskStep:
    """An attempt step with what it runs, looked up once before the session starts.

    step: the session's step. task: the protocol's task (or practice task) it belongs to: its time limit,
    attempts allowed and instructions. scene: that task's scene (``SceneLoader``), parsed once per task.
    """

    step: Step
    task: Task
    scene: Scene

    @property
    def treatment(self) -> str:
        """The treatment the attempts run under (an attempt step always has one)."""
        assert self.step.treatment is not None  # only a preference step has no treatment
        return self.step.treatment


@dataclass
class _Session:
    """What every step of one running session uses: the store and the participant's code, the protocol, the
    terminal, the experimenter and the participant, the factories, the outcome so far, and the world (built
    before the first attempt, closed at the end)."""

    store: StudyStore
    code: str
    protocol: Protocol
    io: TerminalIO
    experimenter: Experimenter
    participant: Participant
    device_factory: DeviceFactory
    display_factory: DisplayFactory | None
    policy_factory: PolicyFactory
    outcome: SessionOutcome
    world: World | None = None


def _attempt_steps(protocol: Protocol, steps: Sequence[Step], scene_loader: SceneLoader) -> dict[str, TaskStep]:
    """{step key: TaskStep} for the attempt steps among ``steps``; every scene is parsed once, before the
    session starts. Practice and study tasks are separate namespaces (a practice may share a task's name)."""
    scenes: dict[tuple[str, str], Scene] = {}
    out: dict[str, TaskStep] = {}
    for step in steps:
        if step.kind is not StepKind.ATTEMPT:
            continue
        task = protocol.practice[step.position] if step.phase == "practice" else protocol.task(step.task)
        if (step.phase, step.task) not in scenes:
            scenes[(step.phase, step.task)] = scene_loader(task)
        out[step.key] = TaskStep(step, task, scenes[(step.phase, step.task)])
    return out


def _questionnaire_step(session: _Session, step: Step) -> None:
    """Ask the questionnaire about ``step``'s treatment and store every answer, then the step as done."""
    session.io.say(f"\nPlease answer a few questions about {step.label}.")
    answers = session.participant.questionnaire(session.protocol.questionnaire, step.label, step)
    assert step.treatment is not None  # a questionnaire step is about one treatment
    for item_id, value in answers.items():
        session.store.save_answer(session.code, step.task, step.treatment, item_id, value)
    session.store.record_step_done(session.code, step.key, {"answers": len(answers)})
    session.io.say("Thank you: your answers are saved.")


def _preference_step(session: _Session, step: Step) -> None:
    """Ask which treatment of the task the participant preferred (by blinded label) and store it."""
    labels = [roman(i) for i in range(len(step.treatments))]
    answer = session.participant.preference(session.protocol.preference.text, labels, step)
    # The store takes the blinded label and resolves the treatment from the allocation itself.
    session.store.save_preference(session.code, step.task, answer.choice, answer.comment)
    session.store.record_step_done(session.code, step.key, {"label": answer.choice})
    session.io.say("Thank you: your preference is saved.")


def _say_session_end(store: StudyStore, io: TerminalIO, outcome: SessionOutcome) -> None:
    """Log how the session ended (a completed, stopped or interrupted one) and tell the terminal."""
    code = outcome.code
    if outcome.end is SessionEnd.COMPLETED:
        store.log_event(code, "session_end", {"steps": outcome.steps_total})
        io.say(f"\nSession {code} is complete. Thank you!")
    elif outcome.end in (SessionEnd.STOPPED, SessionEnd.INTERRUPTED):
        store.log_event(code, f"session_{outcome.end.value}", {"steps_done": outcome.steps_done})
        io.say(f"\nSession {code} stopped after {outcome.steps_done} of {outcome.steps_total} steps; "
               f"run the same command again to resume.")  # fmt: skip
    else:
        io.say(f"\nParticipant {code} aborted.")


def _describe(step: Step) -> str:
    if step.kind is StepKind.PREFERENCE:
        return f"the preference question of task {step.task_index + 1}"
    if step.phase == "practice":
        return step.label
    what = "questionnaire" if step.kind is StepKind.QUESTIONNAIRE else "attempt"
    return f"task {step.task_index + 1} of {step.task_count}, {step.label}, {what}"


def task_of(protocol: Protocol, step: Step) -> Task:
    """The protocol's task (or practice task) that ``step`` belongs to."""
    return protocol.practice[step.position] if step.phase == "practice" else protocol.task(step.task)


def _note(store: StudyStore, code: str, text: str, step: Step) -> None:
    store.log_event(code, "note", {"text": text, "step": step.key})


def _abort(store: StudyStore, code: str, step: Step) -> None:
    store.log_event(code, "abort", {"step": step.key})
    store.record_step_done(code, ABORTED_STEP, {"step": step.key})
    raise _Stop(SessionEnd.ABORTED)


def _prior_attempts(store: StudyStore, code: str, step: Step) -> tuple[int, int, int | None]:
    """(finished, begun, the id of one that succeeded or None) attempts of this step; interrupted ones do not
    count against the attempts allowed."""
    finished = begun = 0
    succeeded = None
    for a in store.attempts(code):
        if a.task == step.task and a.treatment == step.treatment and a.phase == step.phase:
            begun += 1
            finished += a.outcome not in (None, "interrupted")
            if a.outcome == "success":
                succeeded = a.id
    return finished, begun, succeeded


def _run_attempt_step(session: _Session, task_step: TaskStep) -> None:
    """Run ``task_step``'s attempts until one succeeds or the experimenter accepts a failure (or stops)."""
    store, code, io, experimenter, step = session.store, session.code, session.io, session.experimenter, task_step.step
    assert session.world is not None  # built before the first attempt step
    finished, begun, succeeded = _prior_attempts(store, code, step)
    if succeeded is not None:
        # A run killed after the successful attempt was stored and before its step was: the step is done.
        store.record_step_done(code, step.key, {"attempt_id": succeeded, "outcome": "success"})
        return
    io.say(f"\n{_describe(step)}")
    if task_step.task.instructions:
        io.say(f"  instructions: {task_step.task.instructions}")
    # The store numbers every attempt (interrupted ones too: seeds and the data use that number); the
    # experimenter is shown the attempts that count against the limit, and the interrupted ones apart.
    decision = experimenter.before_attempt(step, finished + 1, begun - finished)
    while True:
        if decision is Decision.STOP:
            raise _Stop(SessionEnd.STOPPED)
        if decision is Decision.ABORT:
            _abort(store, code, step)
        begun += 1
        number = begun
        seed = attempt_seed(code, step.key, finished + 1)
        policy = session.policy_factory(session.protocol, task_step.treatment, task_step.scene)
        attempt_id = store.begin_attempt(code, step.task, task_step.treatment, phase=step.phase,
                                         started_at=time.time())  # fmt: skip
        context = AttemptContext(code, step, number, task_step.scene, session.world, seed, finished + 1)
        result = _attempt(session, task_step, attempt_id, policy, context)
        session.outcome.attempts.append(result)
        if result.outcome == "interrupted":
            # Not the participant's doing (Ctrl-C, an unplugged controller, the hardware): kept, repeated on resume.
            store.log_event(code, "attempt_interrupted", {"step": step.key, "attempt_id": attempt_id,
                                                          "reason": result.reason})
            if result.reason == DISCONNECTED:
                store.log_event(code, "disconnect", {"step": step.key, "attempt_id": attempt_id})
                io.say("\nThe input device was disconnected: reconnect it, then run the same command to resume.")
            elif result.reason != INTERRUPTED:
                io.say(f"\nThe attempt was interrupted: {result.reason}.")
            io.say("\nThe arm is stopped. The attempt is kept as interrupted and will be repeated.")
            raise _Stop(SessionEnd.INTERRUPTED)
        finished += 1
        if result.success:
            io.say(f"\nSuccess in {result.completion_time_s:.1f} s.")
            store.record_step_done(code, step.key, {"attempt_id": attempt_id, "outcome": "success"})
            return
        # Counted as the prompt counts: among the attempts against max_attempts, interrupted ones apart.
        io.say(f"\nAttempt {finished} of {step.max_attempts} ended: {result.outcome} ({result.reason}).")
        decision = experimenter.after_failure(step, result, can_retry=finished < step.max_attempts)
        if decision is Decision.RETRY and finished >= step.max_attempts:
            decision = Decision.ACCEPT_FAILURE
        if decision is Decision.ACCEPT_FAILURE:
            store.log_event(code, "failure_accepted", {"step": step.key, "attempt_id": attempt_id})
            store.record_step_done(code, step.key, {"attempt_id": attempt_id, "outcome": result.outcome})
            return
        if decision is Decision.RETRY:
            decision = experimenter.before_attempt(step, finished + 1, begun - finished)


def _attempt(
    session: _Session, task_step: TaskStep, attempt_id: int, policy: AssistancePolicy, context: AttemptContext
) -> AttemptResult:
    """Run attempt ``attempt_id`` in ``context.world`` and store its outcome (kept as interrupted on any error)."""
    store, protocol = session.store, session.protocol
    writer: TrajectoryWriter | None = None
    display: StatusDisplay | None = None
    try:
        # Inside the try: a Ctrl-C or SIGTERM landing here still finishes the attempt as interrupted.
        writer = store.trajectory_writer(attempt_id)
        display = session.display_factory() if session.display_factory is not None else None
        device = session.device_factory(context)
        with device:
            result = run_attempt(
                context.world,
                device,
                policy,
                task_step.scene,
                control_rate_hz=protocol.control_rate_hz,
                perception_rate_hz=protocol.perception_rate_hz,
                time_limit_s=task_step.step.time_limit_s,
                on_sample=writer.append,
                on_intents=lambda t, intents: store.record_intents(attempt_id, t, intents),
                display=display,
                seed=context.seed,
                label=task_step.step.label,
                instructions=task_step.task.instructions,
                mapper=protocol_mapper(protocol),
            )
    except BaseException as exc:
        # The arm is already stopped (run_attempt stops it first); keep the attempt, then let the error out.
        if writer is not None:
            writer.close()
        if display is not None:
            display.close()
        store.finish_attempt(attempt_id, "interrupted", f"error: {type(exc).__name__}: {exc}"[:500],
                             {"ended_at": time.time()})  # fmt: skip
        raise
    writer.close()
    if display is not None:
        display.close()
    store.finish_attempt(attempt_id, result.outcome, result.reason, result.measures())
    return result

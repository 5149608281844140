"""The experimenter's admin commands: ``init``, ``enroll``, ``status``, ``audit``, ``export``.

Which database a command uses (``--db``): ``init`` writes ``data/<study_id>.db`` (the protocol's study id)
unless ``--db PATH`` is given; every other command uses ``--db PATH`` when given, else the only ``*.db`` file
under ``data/`` (relative to the working directory) that is no simulated pilot's (``make pilot`` leaves
``data/vosapaper_pilot.db`` there), and refuses to guess when there are none or several.
Every mistake (a bad protocol, a missing or foreign database, a bad code) is one line and exit code 2, with
nothing written.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.table import Table

from study.errors import UserError
from study.terminal import console as terminal_console
from study.terminal import require_input, styled

if TYPE_CHECKING:
    from study.protocol import Protocol

DB_HELP = "Study database (default: data/<study_id>.db for init, else the only study *.db under data/, pilots skipped)."


def _console() -> Console:
    """Standard output for this command, made at call time so COLUMNS and redirection are those of the call;
    160 columns when not a terminal, so tables written to a file or pipe are not squeezed to 80."""
    width = None if sys.stdout.isatty() or os.environ.get("COLUMNS") else 160
    return terminal_console(width=width)


DbOption = Annotated[Path | None, typer.Option("--db", help=DB_HELP)]


def _text_option(flag: str, help_text: str) -> typer.models.OptionInfo:
    # typer.Option is annotated as returning Any (so that it can stand as any parameter's default).
    option: typer.models.OptionInfo = typer.Option(flag, help=help_text)
    return option


def register(app: typer.Typer) -> None:
    app.command("init")(init)
    app.command("enroll")(enroll)
    app.command("status")(status)
    app.command("audit")(audit)
    app.command("export")(export)


def init(
    protocol: Annotated[Path, typer.Argument(help="The study protocol TOML, e.g. protocols/paper.toml.")],
    db: DbOption = None,
) -> None:
    """Create the study database from a protocol (validated first; nothing is written if it is wrong)."""
    console = _console()
    from study.protocol import load_protocol
    from study.storage import StudyStore, default_db_path

    p = load_protocol(protocol)
    p.load_scenes()  # a broken scene must stop init, not the first session
    path = db if db is not None else default_db_path(p.study_id)
    with StudyStore.create(path, p) as store:
        rows = len(p.design_rows())
        console.print(
            f"Created {path} for study {p.study_id!r}: {len(p.tasks)} task(s), {len(p.treatments)} treatments, "
            f"{len(p.practice)} practice task(s), {p.design.kind} design"
            + (f" ({rows} rows)" if rows else "")
            + f", planned N = {p.planned_n}; protocol sha256 {store.protocol.hash[:12]}."
        )
        console.print(session_length(p))
        if rows and p.planned_n % rows:
            console.print(styled(
                "note:", "yellow", f"planned N = {p.planned_n} is not a multiple of the design's {rows} rows: "
                "the design is balanced only after complete blocks."
            ))


def session_length(protocol: Protocol) -> str:
    """How long one session's attempts can run: the sum of the time limits of the first attempts (every
    practice task, every task under every treatment), and with every attempt ``max_attempts`` allows; one
    sentence. Questionnaires, preferences, instructions and resets come on top."""
    tasks = [(t.time_limit_s, t.max_attempts, 1) for t in protocol.practice]
    tasks += [(t.time_limit_s, t.max_attempts, len(protocol.treatments)) for t in protocol.tasks]
    first = sum(limit * n for limit, _, n in tasks)
    every = sum(limit * attempts * n for limit, attempts, n in tasks)
    count = sum(n for _, _, n in tasks)
    return (f"A session has {count} attempted steps ({len(protocol.practice)} practice, "
            f"{count - len(protocol.practice)} task x treatment): their time limits add up to {first / 60:.0f} min "
            f"on first attempts and {every / 60:.0f} min if every attempt allowed is used; the questionnaires, "
            "preferences and resets come on top.")


_DEMOGRAPHIC_PROMPTS = {
    "age": "Age in years (empty to skip)",
    "gender": "Gender, as the participant describes it (empty to skip)",
    "handedness": "Handedness: left / right / ambidextrous (empty to skip)",
    "robot_experience": "Prior robot experience, 1 none to 7 expert (empty to skip)",
    "game_experience": "Prior video game experience, 1 none to 7 expert (empty to skip)",
}


def _ask_demographics(given: dict[str, str | None]) -> dict[str, str | None]:
    """Prompt for each demographic not given on the command line; re-ask until valid (works on a pipe)."""
    console = _console()
    from study.storage import validate_demographics

    out = dict(given)
    for key, prompt in _DEMOGRAPHIC_PROMPTS.items():
        if out.get(key) not in (None, ""):
            continue
        while True:
            console.print(f"{prompt}: ", end="")
            try:
                answer = input()
            except EOFError:
                raise UserError("input ended before the demographics were complete; nobody was enrolled") from None
            try:
                validate_demographics({key: answer})
            except UserError as exc:
                console.print(styled(str(exc), "red", "; please try again."))
                continue
            out[key] = answer
            break
    return out


def enroll(
    code: Annotated[
        str | None, typer.Argument(help="Pseudonymous code, e.g. P07 (default: the next free P01, P02, ...).")
    ] = None,
    age: Annotated[str | None, _text_option("--age", "Age in years.")] = None,
    gender: Annotated[str | None, _text_option("--gender", "Gender, as the participant describes it.")] = None,
    handedness: Annotated[str | None, _text_option("--handedness", "left / right / ambidextrous.")] = None,
    robot_experience: Annotated[str | None, _text_option("--robot-experience", "Prior robot experience 1-7.")] = None,
    game_experience: Annotated[
        str | None, _text_option("--game-experience", "Prior video game experience 1-7.")
    ] = None,
    ask: Annotated[bool, typer.Option("--ask", help="Ask for each demographic not given as an option.")] = False,
    show_allocation: Annotated[
        bool, typer.Option("--show-allocation", help="Print the treatment order per task (experimenter only).")
    ] = False,
    db: DbOption = None,
) -> None:
    """Enroll a participant: their counterbalanced allocation is fixed and stored now."""
    console = _console()
    from study.design import blinded_label
    from study.storage import StudyStore, resolve_db_path, validate_code, validate_demographics

    if code is not None:
        validate_code(code)
    demographics: dict[str, str | None] = {
        "age": age,
        "gender": gender,
        "handedness": handedness,
        "robot_experience": robot_experience,
        "game_experience": game_experience,
    }
    validate_demographics(demographics)  # refuse a bad option before asking anything else
    if ask:
        require_input("--ask's demographics")
    path = resolve_db_path(db)
    with StudyStore.open(path) as store:
        if store.protocol_replaced:
            changed = "; ".join(store.protocol_replaced)
            console.print(styled("note:", "yellow", f"{changed}: nobody was enrolled yet, so the study now uses the "
                                 f"changed file (logged in {path} as a protocol_updated event); from this enrollment "
                                 "on it is frozen."))
        if ask:
            demographics = _ask_demographics(demographics)
        participant = store.enroll(code, demographics)
        n = len(store.participants())
        planned = store.protocol.planned_n
        console.print(
            f"Enrolled {participant.code} (participant {n} of {planned} planned) in {path}; "
            "the treatment allocation is stored."
        )
        if n > planned:
            console.print(styled("note:", "yellow", f"more participants than the protocol's planned N = {planned}."))
        if show_allocation:
            table = Table(title=f"{participant.code}: treatment order per task (do not show the participant)")
            table.add_column("task")
            for pos in range(len(store.protocol.treatments)):
                table.add_column(blinded_label(pos))
            for task, order in participant.allocation.items():
                table.add_row(task, *order)
            console.print(table)


def step_words(step_key: str | None, protocol: Protocol, allocation: Mapping[str, Sequence[str]]) -> str:
    """A step key in the guide's words, never a treatment's name: ``practice/3`` -> "Practice 3 of 4
    (sag_wrong_oracle)", ``task/shelving/sag/attempt`` -> "shelving, Treatment II, attempts", then
    "..., questionnaire" and "shelving, preference"; None (every step done) -> "done"."""
    if step_key is None:
        return "done"
    from study.session import StepKind, session_steps

    step = next((s for s in session_steps(protocol, allocation) if s.key == step_key), None)
    if step is None:  # a key of another protocol's steps: shown as stored, with no treatment name in it
        return step_key.split("/")[0]
    if step.phase == "practice":
        return f"{step.label} ({step.task})"
    if step.kind is StepKind.PREFERENCE:
        return f"{step.task}, preference"
    what = "questionnaire" if step.kind is StepKind.QUESTIONNAIRE else "attempts"
    return f"{step.task}, {step.label}, {what}"


ABORT_BALANCE = (
    "an abort keeps the participant's data so far and their place in the design: the next enrollment takes the "
    "next row, not theirs. The analysis uses complete cases, so every task they did not finish lacks their "
    "order and is no longer balanced among the participants with data (vosa-study audit shows which orders)."
)


def status(db: DbOption = None) -> None:
    """Every participant's progress at a glance (steps done / total, current step, attempts, failures)."""
    console = _console()
    from study.protocol import load_protocol
    from study.session import ABORTED_STEP
    from study.storage import StudyStore, resolve_db_path

    path = resolve_db_path(db)
    with StudyStore.open(path, verify=False) as store:
        p = store.protocol
        participants = store.participants()
        table = Table(title=f"{p.study_id}: {p.title}")
        for name in ("participant", "sim", "enrolled", "steps", "current step", "attempts", "failures",
                     "interrupted", "running"):
            table.add_column(name, justify="right" if name in ("steps", "attempts", "failures", "interrupted")
                             else "left")
        complete = 0
        aborted: list[str] = []
        for participant in participants:
            prog = store.progress(participant.code)
            where = step_words(prog.current_step, p, participant.allocation)
            if ABORTED_STEP in store.completed_steps(participant.code):
                aborted.append(participant.code)
                where = f"ABORTED at {where}"
            else:
                complete += prog.current_step is None
            table.add_row(
                participant.code,
                "yes" if participant.simulated else "",
                participant.enrolled_at[:16].replace("T", " "),
                f"{prog.steps_done}/{prog.steps_total}",
                where,
                str(prog.attempts),
                str(prog.failures),
                str(prog.interrupted),
                prog.running or "",
            )
        if participants:
            console.print(table)
        console.print(
            f"{path}: {len(participants)} of {p.planned_n} planned participants enrolled, {complete} complete"
            + (f", {len(aborted)} aborted ({', '.join(aborted)})" if aborted else "") + "."
        )
        if aborted:
            console.print(styled("note:", "yellow", ABORT_BALANCE))
        if p.path.is_file():
            try:
                changes = store.protocol_changes(load_protocol(p.path))
            except UserError as exc:
                changes = [str(exc)]
            if changes:
                console.print(styled("warning:", "yellow", "; ".join(changes)))
        else:
            console.print(styled("warning:", "yellow", f"the protocol file {p.path} is missing (a copy is in the "
                                                       "database)."))


def audit(db: DbOption = None) -> None:
    """The counterbalancing's balance per task: positions, neighbour pairs, orders; flags imbalance."""
    console = _console()
    from study.design import audit as audit_design
    from study.design import roman
    from study.session import ABORTED_STEP
    from study.storage import StudyStore, resolve_db_path

    path = resolve_db_path(db)
    with StudyStore.open(path, verify=False) as store:
        p = store.protocol
        participants = store.participants()
        allocations = [participant.allocation for participant in participants]
        result = audit_design(p.design, p.treatment_names, p.task_names, allocations)
        rows = f", {result.n_rows} rows" if result.n_rows else ""
        console.print(f"{p.study_id}: {p.design.kind} design{rows}, {result.n} participants enrolled.")
        for balance in result.tasks:
            table = Table(title=f"{balance.task}: positions", title_justify="left")
            table.add_column("treatment")
            for pos in range(len(p.treatments)):
                table.add_column(roman(pos), justify="right")
            for name, counts in balance.position_counts.items():
                table.add_row(name, *(str(c) for c in counts))
            console.print(table)
            if len(p.treatments) > 1:
                pairs = ", ".join(f"{a}->{b} {n}" for (a, b), n in balance.pair_counts.items())
                console.print(f"  neighbour pairs: {pairs}")
            orders = ", ".join(f"{'-'.join(o)} {n}" for o, n in sorted(balance.order_counts.items()))
            console.print(f"  orders: {orders or 'none yet'}")
        for flag in result.flags:
            console.print(styled("flag:", "yellow", flag))
        if result.in_progress is not None:
            console.print(f"block in progress: {result.in_progress}. Every complete block is balanced; the "
                          "counts above are equal again when this one is complete.")
        elif not result.flags:
            console.print(styled("balanced:", "green", "positions and neighbour pairs are equal in every task."))
        aborted = [x for x in participants if ABORTED_STEP in store.completed_steps(x.code)]
        for participant in aborted:
            orders = "; ".join(f"{task} {'-'.join(order)}" for task, order in participant.allocation.items())
            console.print(f"aborted: {participant.code} ({orders}) is counted above but has no complete data for "
                          "the tasks not finished; the analysis's complete cases lack that order there.")


def export(
    outdir: Annotated[Path, typer.Argument(help="Folder for the export (new, empty, or an earlier export).")],
    db: DbOption = None,
) -> None:
    """Export tidy CSVs, a codebook and dataset_description.json (psych-DS layout) for the analysis."""
    console = _console()
    from study.export import export_study
    from study.storage import resolve_db_path

    path = resolve_db_path(db)
    out = export_study(path, outdir)
    files = sorted((out / "data").glob("*_data.csv"))
    console.print(f"Exported {path} to {out}: {len(files)} data files, codebook.csv, dataset_description.json.")

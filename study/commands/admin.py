"""The experimenter's admin commands: ``init``, ``enroll``, ``status``, ``audit``, ``export``.

Which database a command uses (``--db``): ``init`` writes ``data/<study_id>.db`` (the protocol's study id)
unless ``--db PATH`` is given; every other command uses ``--db PATH`` when given, else the only ``*.db`` file
under ``data/`` (relative to the working directory), and refuses to guess when there are none or several.
Every mistake (a bad protocol, a missing or foreign database, a bad code) is one line and exit code 2, with
nothing written.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from study.errors import UserError
from study.terminal import console as terminal_console
from study.terminal import require_input, styled

DB_HELP = "Study database (default: data/<study_id>.db for init, else the only *.db under data/)."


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
        if rows and p.planned_n % rows:
            console.print(styled(
                "note:", "yellow", f"planned N = {p.planned_n} is not a multiple of the design's {rows} rows: "
                "the design is balanced only after complete blocks."
            ))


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


def _blinded_step(step: str | None, allocation: dict[str, tuple[str, ...]]) -> str:
    """A step key shown without treatment names: task/pick_and_place/sag/attempt -> pick_and_place II attempt."""
    if step is None:
        return "done"
    parts = step.split("/")
    if parts[0] == "task" and len(parts) == 4 and parts[2] in allocation.get(parts[1], ()):
        from study.design import roman

        return f"{parts[1]} {roman(allocation[parts[1]].index(parts[2]))} {parts[3]}"
    return " ".join(parts[1:]) if parts[0] == "task" else step


def status(db: DbOption = None) -> None:
    """Every participant's progress at a glance (steps done / total, current step, attempts, failures)."""
    console = _console()
    from study.protocol import load_protocol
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
        for participant in participants:
            prog = store.progress(participant.code)
            complete += prog.current_step is None
            table.add_row(
                participant.code,
                "yes" if participant.simulated else "",
                participant.enrolled_at[:16].replace("T", " "),
                f"{prog.steps_done}/{prog.steps_total}",
                _blinded_step(prog.current_step, participant.allocation),
                str(prog.attempts),
                str(prog.failures),
                str(prog.interrupted),
                prog.running or "",
            )
        if participants:
            console.print(table)
        console.print(
            f"{path}: {len(participants)} of {p.planned_n} planned participants enrolled, {complete} complete."
        )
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
    from study.storage import StudyStore, resolve_db_path

    path = resolve_db_path(db)
    with StudyStore.open(path, verify=False) as store:
        p = store.protocol
        allocations = [participant.allocation for participant in store.participants()]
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
        if result.flags:
            for flag in result.flags:
                console.print(styled("flag:", "yellow", flag))
        else:
            console.print(styled("balanced:", "green", "positions and neighbour pairs are equal in every task."))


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

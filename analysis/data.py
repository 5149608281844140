"""Reading a study's data into one validated, tidy form: a tidy CSV, an export directory or a study database.

Every reader returns a ``StudyData``: the long table of measures (one row per participant x task x treatment
x measure, from the attempt that counts), the preferences when there are any, and what the report must say
about the data (source, simulated or not, which attempt counted, what was left out and why).

Bad input (a missing column, a non-numeric value, a duplicate row, an unknown source) raises
``study.errors.UserError`` with one line naming the file, the line and what was expected; nothing is written.
"""

from __future__ import annotations

import dataclasses
import functools
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from analysis.items import paper_vocabulary, read_protocol_file, vocabulary_from_text
from analysis.measures import (
    NO_PREFERENCE,
    TASKS,
    TREATMENTS,
    Vocabulary,
    is_no_preference,
    name_key,
    ordered,
    task_key,
    treatment_key,
)
from study.errors import UserError
from study.files import check_regular

ATTEMPT_RULES: tuple[str, ...] = ("successful", "first", "last")
MEASURE_COLUMNS: tuple[str, ...] = ("participant", "task", "treatment", "measure", "value")
PREFERENCE_COLUMNS: tuple[str, ...] = ("participant", "task", "preference")
CELL: list[str] = ["participant", "task_key", "treatment_key", "measure_key"]
_MISSING = frozenset({"", "na", "nan", "n/a", "null", "none"})
_TRUE = frozenset({"true", "1", "yes", "y", "t"})
_FALSE = frozenset({"false", "0", "no", "n", "f"})
_DB_SUFFIXES = frozenset({".db", ".sqlite", ".sqlite3"})


@dataclass(frozen=True, eq=False)
class StudyData:
    """A study's measures and preferences, validated and with names matched.

    measures: columns participant (str), task, treatment, measure (the data's spellings), value (float; NaN
    where the cell is missing), task_key, treatment_key, measure_key (canonical names, see
    ``analysis.measures``). Time in seconds, input magnitude in units of 0.1 s at full deflection, Likert items
    on their questionnaire's scale.
    preferences: columns participant, task, preference (spelling, or "no preference"), task_key,
    preference_key (a treatment key or "no preference"); None when the source has none.
    simulated: "all", "some", "none" or "unknown" (the data have no ``simulated`` column).
    attempt_rule: the rule asked for; attempt_summary: one sentence on how it applied; attempt_notes: the
    cells it left out, one line each; unsuccessful: those cells as (participant, task_key, treatment_key), the
    trials with no attempt that counts (under "successful": every attempt failed), whose time and input are
    missing. ignored_measures: measures in the data that the analysis does not know.
    names: canonical key -> the data's spelling, for tasks, treatments and measures together.
    allocations: each participant's treatment order per task (columns participant, task_key, position (0-based),
    treatment_key), from an export or a database; None for a tidy CSV. protocol: (file name, text) of the
    protocol the study ran under, from an export's ``materials/`` or a database; None when the source has none.
    vocabulary: the measures the analysis knows, the Likert items (key, label, direction, scale) from that
    protocol, or from the paper's protocol or ``--protocol`` for data without one (``analysis.items``).
    """

    measures: pd.DataFrame
    preferences: pd.DataFrame | None
    source: str
    simulated: str = "unknown"
    attempt_rule: str = "successful"
    attempt_summary: str = "each cell holds one attempt"
    attempt_notes: tuple[str, ...] = ()
    unsuccessful: tuple[tuple[str, str, str], ...] = ()
    ignored_measures: tuple[str, ...] = ()
    names: dict[str, str] = field(default_factory=dict)
    allocations: pd.DataFrame | None = None
    protocol: tuple[str, str] | None = None
    vocabulary: Vocabulary = field(default_factory=paper_vocabulary)

    def spell(self, key: str) -> str:
        """The data's spelling of a canonical task, treatment or measure key (the key itself if unseen)."""
        return self.names.get(key, key)

    @property
    def tasks(self) -> list[str]:
        """Task keys present, in the paper's order first."""
        return ordered(set(self.measures["task_key"]), TASKS)

    @property
    def treatments(self) -> list[str]:
        """Treatment keys present, in the paper's order (teleop, sag, vosa) first."""
        return ordered(set(self.measures["treatment_key"]), TREATMENTS)

    @property
    def measure_keys(self) -> list[str]:
        """Known measure keys present, in the vocabulary's order (time and input, then the items)."""
        present = set(self.measures["measure_key"])
        return [key for key in self.vocabulary.keys if key in present]

    @functools.cached_property
    def participants(self) -> list[str]:
        """Participant codes present, sorted."""
        return sorted(pd.unique(self.measures["participant"]))


def load_source(source: str | Path, preferences: str | Path | None = None, attempt: str = "successful",
                protocol: str | Path | None = None) -> StudyData:
    """Read SOURCE, whichever kind it is: a tidy CSV, an export directory (psych-DS) or a study database.

    preferences: an optional preference CSV (participant, task, preference), for a tidy CSV source or to
    replace an export's own. attempt: which attempt counts when a cell holds several ("successful", "first",
    "last"). protocol: a protocol TOML in place of the source's own (an export or a database carries its
    protocol; a tidy CSV otherwise gets the paper's items): read once, it gives the items and becomes
    ``StudyData.protocol`` (what Fig. 3 draws). Raises ``UserError`` on anything it cannot read.
    """
    if attempt not in ATTEMPT_RULES:
        raise UserError(f"--attempt: expected one of {', '.join(ATTEMPT_RULES)}, got {attempt!r}")
    given = None if protocol is None else read_protocol_file(protocol)
    vocabulary = None if given is None else vocabulary_from_text(given[1], given[0], str(protocol))
    path = Path(source)
    if not path.exists():
        raise UserError(f"{path}: no such file or directory; expected a tidy CSV, an export directory or a .db file")
    check_regular(path, "SOURCE")
    if path.is_dir():
        data = read_export(path, attempt=attempt, vocabulary=vocabulary)
    elif path.suffix.lower() in _DB_SUFFIXES:
        data = read_database(path, attempt=attempt, vocabulary=vocabulary)
    elif path.suffix.lower() in (".csv", ".tsv", ".txt"):
        data = read_tidy_csv(path, attempt=attempt, vocabulary=vocabulary)
    else:
        raise UserError(f"{path}: unknown kind of source; expected a tidy .csv, an export directory or a .db file")
    if preferences is not None:
        prefs_path = Path(preferences)
        if not prefs_path.is_file():
            raise UserError(f"{prefs_path}: no such file; expected a preference CSV (participant, task, preference)")
        data = _with_preferences(data, _read_csv(prefs_path), str(prefs_path))
    return data if given is None else dataclasses.replace(data, protocol=given)


def read_tidy_csv(path: str | Path, attempt: str = "successful", vocabulary: Vocabulary | None = None) -> StudyData:
    """A tidy measures CSV: participant, task, treatment, measure, value; optional simulated, attempt, outcome.
    vocabulary: the items it holds (None: the paper's protocol's)."""
    path = Path(path)
    return tidy_from_frame(_read_csv(path), str(path), attempt=attempt, vocabulary=vocabulary)


def read_export(directory: str | Path, attempt: str = "successful", vocabulary: Vocabulary | None = None) -> StudyData:
    """An export directory (psych-DS, see docs/architecture.md "Export"): ``data/*_table-measures_data.csv``,
    ``*_table-preferences_data.csv`` and, for the first / last attempt rules, ``*_table-attempts_data.csv``.
    Its items come from the protocol in ``materials/`` unless ``vocabulary`` is given (the paper's protocol's
    when it has none)."""
    return _read_export(Path(directory), attempt, vocabulary, protocol_place=None)


def _read_export(directory: Path, attempt: str, vocabulary: Vocabulary | None,
                 protocol_place: str | None) -> StudyData:
    """``read_export``; protocol_place: how the report names where the protocol came from (None: its file in
    the export's materials/)."""
    protocol = _materials_protocol(directory / "materials")
    if vocabulary is None and protocol is not None:
        name, text = protocol
        vocabulary = vocabulary_from_text(text, name, protocol_place or str(directory / "materials" / name))
    data_dir = directory / "data" if (directory / "data").is_dir() else directory
    measures_path = _one_table(data_dir, "measures", required=True)
    assert measures_path is not None
    frame = _read_csv(measures_path)
    has_attempt_columns = {"attempt", "outcome"} <= {name_key(c) for c in frame.columns}
    if attempt != "successful" and not has_attempt_columns:
        # The export's measures table already holds the successful attempt; another rule needs every attempt.
        attempts_path = _one_table(data_dir, "attempts", required=False)
        if attempts_path is None:
            raise UserError(
                f"{data_dir}: --attempt {attempt} needs the attempts table (*_table-attempts_data.csv); "
                "this export has none"
            )
        frame = _measures_with_attempts(frame, _read_csv(attempts_path), str(attempts_path), attempt,
                                        vocabulary or paper_vocabulary())
    data = tidy_from_frame(frame, str(measures_path), attempt=attempt, vocabulary=vocabulary)
    prefs_path = _one_table(data_dir, "preferences", required=False)
    if prefs_path is not None:
        data = _with_preferences(data, _read_csv(prefs_path), str(prefs_path))
    allocations_path = _one_table(data_dir, "allocations", required=False)
    allocations = None if allocations_path is None else _allocations(_read_csv(allocations_path), str(allocations_path))
    return dataclasses.replace(data, allocations=allocations, protocol=protocol)


def _allocations(frame: pd.DataFrame, source: str) -> pd.DataFrame:
    """An export's allocations table as participant, task_key, position (0-based int), treatment_key."""
    frame = _normalised_columns(frame)
    _require_columns(frame, ("participant", "task", "position", "treatment"), source, "the allocations table")
    lines = pd.Series(np.arange(len(frame)) + 2, index=frame.index)
    positions = _numbers(frame["position"], lines, source, "position")
    if positions.isna().any():
        raise UserError(f"{source}: line {int(lines[positions.isna()].iloc[0])}: column 'position' is empty; "
                        "expected the treatment's 0-based place in the order")
    return pd.DataFrame({
        "participant": frame["participant"].str.strip(),
        "task_key": frame["task"].map(task_key),
        "position": positions.astype(int),
        "treatment_key": frame["treatment"].map(treatment_key),
    })


def _materials_protocol(materials: Path) -> tuple[str, str] | None:
    """(file name, text) of the protocol an export keeps in ``materials/`` (the one TOML at its top level;
    scenes sit in sub-folders), or None when there is none or several."""
    found = sorted(materials.glob("*.toml")) if materials.is_dir() else []
    return (found[0].name, found[0].read_text(encoding="utf-8")) if len(found) == 1 else None


def read_database(path: str | Path, attempt: str = "successful", vocabulary: Vocabulary | None = None) -> StudyData:
    """A study database (``data/<study>.db``): exported to a temporary directory with
    ``study.export.export_study`` and read from there, so the analysis never depends on the schema. Its items
    come from the protocol the database stores unless ``vocabulary`` is given."""
    path = Path(path)
    try:
        from study.export import export_study
    except ImportError:
        raise UserError(
            f"{path}: reading a database needs study.export.export_study, which this installation lacks; "
            "run `vosa-study export DIR` and analyse DIR instead"
        ) from None
    with tempfile.TemporaryDirectory(prefix="vosa-analysis-") as tmp:
        export_study(path, Path(tmp))
        try:
            data = _read_export(Path(tmp), attempt, vocabulary, protocol_place=f"the protocol stored in {path}")
        except UserError as exc:  # it names the export's files, deleted with it: name the database instead
            raise UserError(str(exc).replace(f"{tmp}/", f"{path}: ").replace(tmp, str(path))) from None
    return dataclasses.replace(data, source=str(path))


def tidy_from_frame(frame: pd.DataFrame, source: str, attempt: str = "successful",
                    vocabulary: Vocabulary | None = None) -> StudyData:
    """Validate a measures table (all columns as strings) and pick the attempt that counts.

    ``frame``'s row i is line i + 2 of ``source`` (line 1 is the header), which is how errors name lines.
    vocabulary: the measures to keep, with the items' scale (None: the paper's protocol's).
    """
    vocabulary = vocabulary or paper_vocabulary()
    frame = _normalised_columns(frame)
    _require_columns(frame, MEASURE_COLUMNS, source, "a tidy measures table")
    df = pd.DataFrame(
        {
            "participant": frame["participant"].str.strip(),
            "task": frame["task"].str.strip(),
            "treatment": frame["treatment"].str.strip(),
            "measure": frame["measure"].str.strip(),
        }
    )
    df["line"] = np.arange(len(df)) + 2
    for column in ("participant", "task", "treatment", "measure"):
        empty = df[column] == ""
        if empty.any():
            line = int(df.loc[empty, "line"].iloc[0])
            raise UserError(f"{source}: line {line}: column {column!r} is empty; expected a name")
    df["value"] = _numbers(frame["value"], df["line"], source, "value")
    # Names are matched on their canonical key; the unique values are few, so map those, not every row.
    for column, keyer in (("task", task_key), ("treatment", treatment_key), ("measure", vocabulary.key)):
        uniques = pd.unique(df[column])
        df[f"{column}_key"] = df[column].map({u: keyer(u) for u in uniques})
    simulated = "unknown"
    if "simulated" in frame.columns:
        flags = _booleans(frame["simulated"], df["line"], source)
        simulated = "all" if flags.all() else ("none" if not flags.any() else "some")
    if "attempt" in frame.columns:
        df["attempt"] = _numbers(frame["attempt"], df["line"], source, "attempt")
        df["outcome"] = frame["outcome"].str.strip().str.lower() if "outcome" in frame.columns else ""
    known = df["measure_key"].isin(vocabulary.keys)
    ignored = tuple(sorted(set(df.loc[~known, "measure"])))
    df = df[known]
    _check_values(df, source, vocabulary)
    df, summary, notes, unsuccessful = _select_attempts(df, source, attempt, has_outcome="outcome" in frame.columns)
    if df.empty:
        raise UserError(f"{source}: no rows with a known measure; expected measures among "
                        f"{', '.join(vocabulary.keys)} (items from {vocabulary.source})")
    names = _spellings(df)
    measures = df[["participant", "task", "treatment", "measure", "value", "task_key", "treatment_key", "measure_key"]]
    return StudyData(
        measures=measures.reset_index(drop=True),
        preferences=None,
        source=source,
        simulated=simulated,
        attempt_rule=attempt,
        attempt_summary=summary,
        attempt_notes=notes,
        unsuccessful=unsuccessful,
        ignored_measures=ignored,
        names=names,
        vocabulary=vocabulary,
    )


def _read_csv(path: Path) -> pd.DataFrame:
    """Every column as a string, nothing turned into NaN by pandas (we decide what counts as missing)."""
    check_regular(path, "the CSV")
    try:
        return pd.read_csv(path, dtype=str, keep_default_na=False, sep=None if path.suffix == ".tsv" else ",",
                           engine="python" if path.suffix == ".tsv" else "c")
    except pd.errors.EmptyDataError:
        raise UserError(f"{path}: the file is empty; expected a CSV with a header line") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        detail = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise UserError(f"{path}: not a readable CSV ({detail})") from None


def _normalised_columns(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.rename(columns={c: name_key(c) for c in frame.columns})


def _require_columns(frame: pd.DataFrame, columns: tuple[str, ...], source: str, what: str) -> None:
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise UserError(
            f"{source}: missing column(s) {', '.join(missing)}; {what} needs the columns {', '.join(columns)}"
        )


def _numbers(column: pd.Series, lines: pd.Series, source: str, name: str) -> pd.Series:
    """Floats, NaN where the cell is empty or NA; anything else non-numeric is refused."""
    text = column.str.strip()
    missing = text.str.lower().isin(_MISSING)
    values = pd.to_numeric(text.where(~missing), errors="coerce")
    bad = (values.isna() & ~missing) | np.isinf(values.fillna(0.0))
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        raise UserError(
            f"{source}: line {int(lines.iloc[i])}: column {name!r}: expected a finite number, got {column.iloc[i]!r}"
        )
    return values.astype(float).set_axis(lines.index)


def _booleans(column: pd.Series, lines: pd.Series, source: str) -> pd.Series:
    text = column.str.strip().str.lower()
    bad = ~text.isin(_TRUE | _FALSE)
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        raise UserError(
            f"{source}: line {int(lines.iloc[i])}: column 'simulated': expected true or false, got {column.iloc[i]!r}"
        )
    return text.isin(_TRUE)


MAX_MEASURE_VALUE = 1e12  # seconds or input magnitude: far beyond any attempt's, far below overflow


def _check_values(df: pd.DataFrame, source: str, vocabulary: Vocabulary) -> None:
    """Values outside a measure's range are refused: they would bias every test that uses them."""
    low, high = vocabulary.scale
    items = vocabulary.likert_keys
    key, value = df["measure_key"], df["value"]
    checks = [
        ((key == "time_s") & (value <= 0.0), "a positive time in seconds"),
        ((key == "input_magnitude") & (value < 0.0), "a non-negative input magnitude"),
        # 1e300 is a finite float, but its squares overflow every test's sums (numpy warnings, no result).
        (~key.isin(items) & (value.abs() > MAX_MEASURE_VALUE), f"a value below {MAX_MEASURE_VALUE:g}"),
        (key.isin(items) & ((value < low) | (value > high)), f"a Likert answer from {low} to {high}"),
        # A missing value (NaN) is a missing cell, dropped by the complete-case rule, not a fractional answer.
        (key.isin(items) & value.notna() & (value != np.floor(value)),
         f"a whole-number Likert answer from {low} to {high}"),
    ]
    for bad, expected in checks:
        if bad.any():
            row = df[bad].iloc[0]
            raise UserError(
                f"{source}: line {int(row['line'])}: measure {row['measure']!r}: expected {expected}, "
                f"got {row['value']:g}"
            )


def _duplicate_error(df: pd.DataFrame, subset: list[str], source: str, what: str) -> None:
    dup = df.duplicated(subset=subset, keep=False)
    if not dup.any():
        return
    first = df[dup].iloc[0]
    same = df[dup]
    for column in subset:
        same = same[same[column] == first[column]]
    lines = ", ".join(str(int(x)) for x in same["line"].iloc[:4])
    # Name the cell by the data's spellings (task, not task_key), as the person wrote it.
    shown = [c.removesuffix("_key") for c in subset if c != "attempt"]
    cell = ", ".join(f"{c} {first[c]}" for c in shown)
    attempt = f", attempt {first['attempt']:g}" if "attempt" in subset else ""
    raise UserError(f"{source}: duplicate rows for {cell}{attempt} (lines {lines}); expected one row per {what}")


def _select_attempts(
    df: pd.DataFrame, source: str, rule: str, has_outcome: bool
) -> tuple[pd.DataFrame, str, tuple[str, ...], tuple[tuple[str, str, str], ...]]:
    """Keep one row per cell: the attempt that counts under ``rule``; rows without an attempt number (the
    questionnaire answers) are attempt-independent. Interrupted attempts (cut off by a crash and repeated)
    never count. Returns the rows kept, a summary, a note per trial left out and those trials as
    (participant, task_key, treatment_key)."""
    one_per_cell = "participant x task x treatment x measure"
    if "attempt" not in df.columns:
        _duplicate_error(df, CELL, source, one_per_cell)
        return df, "each cell holds one attempt", (), ()
    plain = df[df["attempt"].isna()]
    tried = df[df["attempt"].notna()]
    _duplicate_error(plain, CELL, source, one_per_cell)
    _duplicate_error(tried, [*CELL, "attempt"], source, f"{one_per_cell} x attempt")
    both = plain.merge(tried[CELL].drop_duplicates(), on=CELL)
    if not both.empty:
        row = both.iloc[0]
        raise UserError(
            f"{source}: line {int(row['line'])}: participant {row['participant']}, task {row['task']}, treatment "
            f"{row['treatment']}, measure {row['measure']} has rows with and without an attempt number; "
            "expected one or the other"
        )
    if tried.empty:
        return plain, "each cell holds one attempt", (), ()
    several = int((tried.groupby(CELL, sort=False).size() > 1).sum())
    counted = tried[~tried["outcome"].str.startswith("interrupt")]
    if rule == "successful":
        if not has_outcome and several:
            raise UserError(
                f"{source}: cells hold several attempts but there is no 'outcome' column; "
                "expected an outcome per attempt, or --attempt first / last"
            )
        if has_outcome:
            counted = counted[counted["outcome"].str.startswith("success")]
    # "successful" keeps the last success, as study.export marks the attempt that counts (normally the only one).
    keep: Literal["first", "last"] = "first" if rule == "first" else "last"
    chosen = counted.sort_values("attempt", kind="stable").drop_duplicates(CELL, keep=keep)
    lost = tried.merge(chosen[CELL], on=CELL, how="left", indicator=True)
    lost = lost[lost["_merge"] == "left_only"]
    notes: list[str] = []
    unsuccessful: list[tuple[str, str, str]] = []
    trial = ["participant", "task_key", "treatment_key"]
    for _, group in lost.groupby(trial, sort=True):
        first = group.iloc[0]
        unsuccessful.append((str(first["participant"]), str(first["task_key"]), str(first["treatment_key"])))
        outcomes = group.drop_duplicates("attempt").sort_values("attempt")["outcome"].replace("", "no outcome")
        why = "no successful attempt" if rule == "successful" else "no completed attempt"
        notes.append(
            f"{first['participant']}, {first['task']}, {first['treatment']}: {why} "
            f"({len(outcomes)} attempt(s): {', '.join(outcomes)}); its time and input are missing"
        )
    cells = int(tried[CELL].drop_duplicates().shape[0])
    summary = (
        f"the {rule} attempt counted; {several} of {cells} measured cells held several attempts"
        if several
        else f"each cell holds one attempt (rule: {rule})"
    )
    return pd.concat([plain, chosen]).sort_values("line"), summary, tuple(notes), tuple(unsuccessful)


def _measures_with_attempts(measures: pd.DataFrame, attempts: pd.DataFrame, source: str, rule: str,
                            vocabulary: Vocabulary) -> pd.DataFrame:
    """Replace the objective measures of an export's measures table with every attempt's, from the attempts
    table (participant, task, treatment, attempt, outcome and a column per objective measure)."""
    attempts = _normalised_columns(attempts)
    _require_columns(attempts, ("participant", "task", "treatment", "attempt", "outcome"), source, "the attempts table")
    objective = [c for c in attempts.columns
                 if vocabulary.key(c) in vocabulary and not vocabulary.measure(vocabulary.key(c)).likert]
    if not objective:
        raise UserError(
            f"{source}: --attempt {rule} needs the attempts table to hold the measures (time_s, input_magnitude); "
            "it has none"
        )
    long = attempts.melt(
        id_vars=["participant", "task", "treatment", "attempt", "outcome"], value_vars=objective,
        var_name="measure", value_name="value",
    )
    measures = _normalised_columns(measures)
    objective_keys = {vocabulary.key(c) for c in objective}
    subjective = measures[~measures["measure"].map(vocabulary.key).isin(objective_keys)].copy()
    subjective["attempt"] = ""
    subjective["outcome"] = ""
    columns = [*MEASURE_COLUMNS, "attempt", "outcome"] + (["simulated"] if "simulated" in measures.columns else [])
    if "simulated" in measures.columns:
        sim = measures.drop_duplicates("participant").set_index("participant")["simulated"]
        long["simulated"] = long["participant"].map(sim).fillna("false")
    return pd.concat([subjective[columns], long[columns]], ignore_index=True)


def _one_table(directory: Path, table: str, required: bool) -> Path | None:
    found = sorted(directory.glob(f"*_table-{table}_data.csv"))
    if len(found) > 1:
        raise UserError(f"{directory}: several {table} tables ({', '.join(p.name for p in found)}); expected one")
    if not found:
        if required:
            raise UserError(
                f"{directory}: no *_table-{table}_data.csv; expected an export directory (vosa-study export)"
            )
        return None
    return found[0]


def _spellings(df: pd.DataFrame) -> dict[str, str]:
    """Each key's most frequent spelling in the data (ties: the first seen)."""
    names: dict[str, str] = {}
    for column in ("task", "treatment", "measure"):
        counts = df.groupby([f"{column}_key", column], sort=False).size().reset_index(name="n")
        counts = counts.sort_values("n", ascending=False, kind="stable").drop_duplicates(f"{column}_key")
        names.update(dict(zip(counts[f"{column}_key"], counts[column], strict=True)))
    return names


def _with_preferences(data: StudyData, frame: pd.DataFrame, source: str) -> StudyData:
    """Attach a preference table (participant, task, preference), checked against the measures' treatments."""
    frame = _normalised_columns(frame)
    _require_columns(frame, PREFERENCE_COLUMNS, source, "a preference table")
    prefs = pd.DataFrame(
        {c: frame[c].str.strip() for c in PREFERENCE_COLUMNS},
    )
    prefs["line"] = np.arange(len(prefs)) + 2
    for column in ("participant", "task"):
        empty = prefs[column] == ""
        if empty.any():
            raise UserError(f"{source}: line {int(prefs.loc[empty, 'line'].iloc[0])}: column {column!r} is empty")
    prefs["task_key"] = prefs["task"].map(task_key)
    none = prefs["preference"].map(is_no_preference)
    prefs["preference_key"] = prefs["preference"].map(treatment_key).where(~none, NO_PREFERENCE)
    treatments = set(data.measures["treatment_key"])
    unknown = ~none & ~prefs["preference_key"].isin(treatments)
    if unknown.any():
        row = prefs[unknown].iloc[0]
        spelled = ", ".join(data.spell(t) for t in ordered(treatments, TREATMENTS))
        raise UserError(
            f"{source}: line {int(row['line'])}: preference {row['preference']!r} is not a treatment of the data; "
            f"expected one of {spelled} or 'none'"
        )
    _duplicate_error(prefs, ["participant", "task_key"], source, "participant x task")
    names = dict(data.names)
    for key, spelling in zip(prefs["task_key"], prefs["task"], strict=True):
        names.setdefault(key, spelling)
    prefs["preference"] = [
        NO_PREFERENCE if k == NO_PREFERENCE else names.get(k, p)
        for k, p in zip(prefs["preference_key"], prefs["preference"], strict=True)
    ]
    out = prefs[["participant", "task", "preference", "task_key", "preference_key"]].reset_index(drop=True)
    return dataclasses.replace(data, preferences=out, names=names)

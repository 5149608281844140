"""Where an analysis takes its Likert items from: the study's own protocol, never a list in this package.

An export keeps the protocol it ran under in ``materials/`` and a study database stores it (both reach
``StudyData.protocol``); only its ``[questionnaire]`` table is read, by ``study.protocol``'s own rules
(``questionnaire_from_text``), so neither the simulator nor the scenes are needed. Data with no protocol (a
tidy CSV from another lab) use the paper's protocol, ``protocols/paper.toml`` beside this package, or the one
``--protocol`` names.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

from analysis.measures import Vocabulary
from study.errors import ConfigError, UserError
from study.files import check_regular
from study.protocol import questionnaire_from_text

PAPER_PROTOCOL: Path = Path(__file__).resolve().parents[1] / "protocols" / "paper.toml"


def vocabulary_from_text(text: str, name: str, source: str) -> Vocabulary:
    """The vocabulary of a protocol's TOML ``text`` (``name``: its file name in errors; ``source``: where it
    came from, for the report). UserError, one line, when its questionnaire is not valid."""
    try:
        questionnaire = questionnaire_from_text(text, name)
    except ConfigError as exc:
        raise UserError(f"the study's protocol ({source}): {exc}") from None
    return Vocabulary.from_questionnaire(questionnaire, source)


def read_protocol_file(path: str | Path) -> tuple[str, str]:
    """(file name, text) of the protocol file at ``path`` (``--protocol``), as ``StudyData.protocol`` holds a
    source's own; UserError naming the option when it cannot be read."""
    path = Path(path)
    check_regular(path, "--protocol")
    try:
        return path.name, path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"--protocol {path}: no such file; expected a study protocol TOML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"--protocol {path}: not a readable UTF-8 text file ({exc})") from None


def vocabulary_from_file(path: str | Path) -> Vocabulary:
    """The vocabulary of the protocol file at ``path`` (``--protocol``); UserError when it cannot be read."""
    name, text = read_protocol_file(path)
    return vocabulary_from_text(text, name, str(path))


@functools.cache
def paper_vocabulary() -> Vocabulary:
    """The items of the paper's protocol (``PAPER_PROTOCOL``): what data without a protocol of their own are
    read with."""
    if not PAPER_PROTOCOL.is_file():
        raise UserError(f"{PAPER_PROTOCOL}: the paper's protocol is missing, and the data name no protocol; pass "
                        "--protocol FILE.toml to say which items the study asked")
    source = f"{PAPER_PROTOCOL.name} (the paper's protocol: the data carry none)"
    return dataclasses.replace(vocabulary_from_file(PAPER_PROTOCOL), source=source)

"""One reader for the project's TOML files (study protocols and task scenes).

``read_toml(path, what)`` reads a file and ``parse_toml(text, file)`` parses it; every failure is a
``study.errors.ConfigError(file, key, expected, got)``, one line. ``ConfigTable`` then gives typed access to
one table, each mistake a ConfigError naming the dotted key (``tasks.shelving.time_limit_s``,
``objects[0].position``):

    top = ConfigTable(file, parse_toml(text, file))
    rate = top.number("control_rate_hz", low=1, high=1000)          # required: a missing key is an error
    camera = top.table("camera", required=False)                    # absent: an empty table (the defaults)
    width = camera.integer("width", 320, low=16, high=4096)         # optional, with its default
    camera.done()                                                    # a key nobody asked for is an error
    top.done()

Rules, the same for every file:

- A key is required unless a default is given. A required key that is missing while a key of a similar name
  is present is reported as that key's typo ("no such key; did you mean ...?").
- ``done()`` refuses every key of the table that no accessor asked for, with a "did you mean" suggestion and
  the keys the table knows: a typo never passes silently. ``refuse(name, why)`` refuses a key that exists
  elsewhere but not in this context (a seed for a non-random design).
- Numbers are finite ints or floats (never true / false), within the bounds given; integers are TOML
  integers; strings are non-empty unless read as ``text``; names match ``NAME``.

``diff_keys(old_text, new_text)`` says in a few phrases what changed between two versions of a file (the
store's refusal of a protocol edited after enrollment names them).
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import Any, Final

from study.errors import ConfigError


class Required:
    """The default of a required key (no default)."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Final = Required()
# A table's own name: lower-case letters, digits and _, starting with a letter (tasks, treatments, items).
NAME: Final = re.compile(r"[a-z][a-z0-9_]{0,39}")
NAME_EXPECTED: Final = "a name of lower-case letters, digits and _ starting with a letter"
# How alike a present key must be to a missing required one (or an unknown key to a known one) to be named
# as its typo: 0.8 catches a swapped or doubled letter ("speeed_m_s", "titel") but not a different word.
_TYPO_CUTOFF: Final = 0.8
_SUGGEST_CUTOFF: Final = 0.7

TomlValue = object  # what tomllib gives: str, int, float, bool, date/time, list, dict


def read_toml(path: Path, file: str, what: str) -> str:
    """The text of the ``what`` file ("protocol", "scene") at ``path``, named ``file`` in errors; a ConfigError
    (key "(file)") when it is missing, not a file, unreadable or not UTF-8."""
    try:
        path.stat()
        if not path.is_file():
            raise ConfigError(file, "(file)", f"an existing {what} file", "not a file")
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(file, "(file)", f"an existing {what} file", "no such file") from None
    except PermissionError as exc:
        raise ConfigError(file, "(file)", "a readable file", exc.strerror) from None
    except (OSError, ValueError, RuntimeError) as exc:  # a NUL byte, a symbolic link loop, a path too long
        raise ConfigError(file, "(file)", f"a usable path to a {what} file", str(exc)) from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(file, "(file)", "UTF-8 text", f"undecodable byte at offset {exc.start}") from None


def parse_toml(text: str, file: str) -> dict[str, TomlValue]:
    """The TOML document ``text`` as a dict; a ConfigError (key "(file)") naming ``file`` when it is not TOML."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(file, "(file)", "valid TOML", str(exc)) from None
    except RecursionError:
        raise ConfigError(file, "(file)", "TOML nested a few levels deep", "nested too deeply") from None


def _is_number(value: object) -> bool:
    # TOML booleans are Python ints; a true/false is never a number here.
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def bounds_text(kind: str, low: float | None, high: float | None, low_open: bool = False) -> str:
    """"a number >= 0 and <= 1", "an integer >= 1", "a number > 0": what a bounded value must be."""
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        parts.append(f"<= {high:g}")
    return kind + (f" {' and '.join(parts)}" if parts else "")


class ConfigTable:
    """Typed access to one TOML table of ``file``; ``prefix`` is its dotted key ("assistance.", "objects[2].").

    Every accessor takes the key's name and, for an optional key, its default; it records the key as known, so
    that ``done()`` can refuse the rest.
    """

    def __init__(self, file: str, data: Mapping[str, TomlValue], prefix: str = "") -> None:
        self.file, self.data, self.prefix = file, data, prefix
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        """The dotted key of ``name`` in this table."""
        return f"{self.prefix}{name}"

    def error(self, name: str, expected: str, got: object = None) -> ConfigError:
        """A ConfigError for the key ``name`` of this table."""
        return ConfigError(self.file, self.key(name), expected, got)

    def has(self, name: str) -> bool:
        """Whether the key is present (it still counts as unknown until an accessor reads it)."""
        return name in self.data

    def raw(self, name: str, default: object = REQUIRED, expected: str = "a value") -> object:
        """The key's value as TOML gave it, or ``default`` when absent; a missing required key is an error
        (reported as the typo of a present key of a similar name, when there is one)."""
        self.used.add(name)
        if name in self.data:
            return self.data[name]
        if default is REQUIRED:
            unread = [k for k in self.data if k not in self.used]
            typo = difflib.get_close_matches(name, unread, n=1, cutoff=_TYPO_CUTOFF)
            if typo:
                raise self.error(typo[0], f"no such key (unknown key; did you mean {name}?)")
            raise self.error(name, f"{expected} (the key is missing)")
        return default

    def string(self, name: str, default: str | Required = REQUIRED, pattern: re.Pattern[str] | None = None,
               expected: str | None = None, choices: Sequence[str] | None = None) -> str:
        """A non-empty string; one of ``choices`` or matching ``pattern`` when given."""
        if expected is None:
            expected = " or ".join(f'"{c}"' for c in choices) if choices else "a non-empty string"
        value = self.raw(name, default, expected)
        if not isinstance(value, str) or not value.strip():
            raise self.error(name, expected, value)
        if (pattern is not None and not pattern.fullmatch(value)) or (choices is not None and value not in choices):
            raise self.error(name, expected, value)
        return value

    def text(self, name: str, default: str = "") -> str:
        """An optional free text (may be empty)."""
        value = self.raw(name, default, "a string")
        if not isinstance(value, str):
            raise self.error(name, "a string", value)
        return value

    def name_of(self, name: str, known: Collection[str], what: str, default: str | Required = REQUIRED) -> str:
        """A string naming one of ``known`` (e.g. ``what`` = "an object": a scene's objects); "" only as a
        default."""
        if default == "" and not self.has(name):
            self.used.add(name)
            return ""
        value = self.string(name, default)
        if value not in known:
            raise self.error(name, f"the name of {what} in this scene", value)
        return value

    def boolean(self, name: str, default: bool | Required = REQUIRED) -> bool:
        """true or false."""
        value = self.raw(name, default, "true or false")
        if not isinstance(value, bool):
            raise self.error(name, "true or false", value)
        return value

    def number(self, name: str, default: float | Required = REQUIRED, low: float | None = None,
               high: float | None = None, low_open: bool = False, expected: str | None = None) -> float:
        """A finite number >= low (> low with ``low_open``) and <= high, as a float."""
        expected = expected or bounds_text("a number", low, high, low_open)
        value = self.raw(name, default, expected)
        if not _is_number(value):
            raise self.error(name, expected, value)
        v = float(value)  # type: ignore[arg-type]  # _is_number checked it
        if (low is not None and (v < low or (low_open and v == low))) or (high is not None and v > high):
            raise self.error(name, expected, value)
        return v

    def integer(self, name: str, default: int | Required = REQUIRED, low: int | None = None,
                high: int | None = None) -> int:
        """A TOML integer within [low, high]."""
        expected = bounds_text("an integer", low, high)
        value = self.raw(name, default, expected)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, expected, value)
        if (low is not None and value < low) or (high is not None and value > high):
            raise self.error(name, expected, value)
        return value

    def numbers(self, name: str, length: int, default: Sequence[float] | Required = REQUIRED, *,
                positive: bool = False, expected: str | None = None) -> tuple[float, ...]:
        """A list of ``length`` finite numbers (each > 0 with ``positive``), e.g. a position (x, y, z) in
        metres, as a tuple of floats."""
        expected = expected or f"a list of {length} {'positive ' if positive else ''}numbers"
        value = self.raw(name, default, expected)
        if (not isinstance(value, list | tuple) or len(value) != length or not all(_is_number(v) for v in value)
                or (positive and not all(v > 0 for v in value))):
            raise self.error(name, expected, value)
        return tuple(float(v) for v in value)

    def points(self, name: str, length: int) -> list[tuple[float, ...]]:
        """A required list of points, each a list of ``length`` numbers; an error names the point
        (``oracle.positions[1]``)."""
        value = self.raw(name, REQUIRED, f"a list of points of {length} numbers")
        if not isinstance(value, list):
            raise self.error(name, f"a list of points of {length} numbers", value)
        return [ConfigTable(self.file, {f"{name}[{i}]": p}, self.prefix).numbers(f"{name}[{i}]", length)
                for i, p in enumerate(value)]

    def string_list(self, name: str, required: bool = True,
                    expected: str = "a list of strings") -> tuple[str, ...] | None:
        """A list of non-empty strings; None when absent and not required."""
        value = self.raw(name, REQUIRED if required else None, expected)
        if value is None:
            return None
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) and v.strip() for v in value):
            raise self.error(name, expected, value)
        return tuple(value)

    def table(self, name: str, required: bool = True) -> ConfigTable:
        """The sub-table ``name``; an empty one when it is absent and not required (its keys' defaults)."""
        value = self.raw(name, REQUIRED if required else {}, "a table")
        if not isinstance(value, dict):
            raise self.error(name, "a table", value)
        return ConfigTable(self.file, value, f"{self.key(name)}.")

    def named_tables(self, name: str, required: bool = True) -> list[tuple[str, ConfigTable]]:
        """A table of tables keyed by name ([tasks.pick_and_place], ...), in file order; each name matches
        ``NAME``."""
        outer = self.table(name, required)
        out = []
        for child in outer.data:
            if not NAME.fullmatch(child):
                raise outer.error(child, NAME_EXPECTED, child)
            out.append((child, outer.table(child)))
        return out

    def tables(self, name: str, required: bool = False) -> list[ConfigTable]:
        """An array of tables ([[objects]]), each keyed ``name[i].``."""
        value = self.raw(name, REQUIRED if required else [], "an array of tables ([[...]])")
        if not isinstance(value, list) or not all(isinstance(x, dict) for x in value):
            raise self.error(name, f"an array of tables ([[{self.key(name)}]])", value)
        return [ConfigTable(self.file, x, f"{self.key(name)}[{i}].") for i, x in enumerate(value)]

    def refuse(self, name: str, why: str) -> None:
        """Refuse the key ``name`` when present: it belongs elsewhere (``why`` says where it would apply)."""
        if name in self.data:
            raise self.error(name, why, self.data[name])

    def done(self) -> None:
        """Refuse every key no accessor asked for: a typo must not pass silently."""
        for name in self.data:
            if name not in self.used:
                near = difflib.get_close_matches(name, sorted(self.used), n=1, cutoff=_SUGGEST_CUTOFF)
                hint = f"; did you mean {near[0]}?" if near else ""
                known = ", ".join(sorted(self.used)) or "none"
                raise self.error(name, f"no such key (unknown key{hint}); the keys of this table: {known}")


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

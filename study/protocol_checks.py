"""What a protocol must hold beyond each key's own rules: the checks run on a protocol file once it is parsed
(``study.protocol.load_protocol``), so a study that could never be analysed or enrolled is refused at
``init`` (and before a pilot's or a sweep's first session), not after every session has run.

* ``planned_n`` at most ``MAX_PLANNED_N``: the participant codes (P01 ... P10000) are sized by it;
* the treatments the analysis finds by name: H1-H5 and the report's non-inferiority test compare the
  treatments named ``vosa`` and ``sag`` (and ``teleop``); a treatment named after a kind must be of that kind,
  and ``vosa`` and ``sag`` must both be there. Other arms (``[treatments.vosa_no_return] kind = "vosa"``) may
  be added beside them.

A stored protocol (the copy in a study database) is not checked again: a study keeps the rules it began with.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from study.errors import ConfigError

if TYPE_CHECKING:
    from study.protocol import Protocol

MAX_PLANNED_N = 10_000
# The treatments the analysis's hypotheses and its default non-inferiority pair (--treatment vosa
# --reference sag) name; analysis/hypotheses.py matches them by name.
ANALYSED_TREATMENTS: tuple[str, ...] = ("vosa", "sag")


def check_protocol(protocol: Protocol, file: str) -> None:
    """Refuse (ConfigError naming ``file`` and the key) a protocol that passes every key's rules but cannot be
    run to its analysis (see the module docstring)."""
    if protocol.planned_n > MAX_PLANNED_N:
        raise ConfigError(file, "planned_n", f"an integer from 1 to {MAX_PLANNED_N:,} (the participant codes are "
                          "sized by it)", protocol.planned_n)
    kinds = {t.name: t.kind for t in protocol.treatments}
    for name, kind in kinds.items():
        if name in ("teleop", "sag", "vosa") and kind != name:
            raise ConfigError(file, f"treatments.{name}.kind", f'"{name}": the analysis reads a treatment named '
                              f"{name} as {name}", kind)
    missing = [name for name in ANALYSED_TREATMENTS if name not in kinds]
    if missing:
        renamed = [f"{n} (kind {k})" for n, k in kinds.items() if k in missing]
        hint = f"; rename {', '.join(renamed)} to its kind" if renamed else ""
        raise ConfigError(file, "treatments", f"treatments named {' and '.join(ANALYSED_TREATMENTS)} (the analysis "
                          f"compares them by name: H1-H5, non-inferiority){hint}", sorted(kinds))

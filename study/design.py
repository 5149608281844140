"""Counterbalancing and blinding (design 3.2): which order of treatments each participant gets in each task.

Designs (``DesignSpec.kind``):

- ``williams`` (the default): a Williams design. Each treatment appears in each position equally often and
  each ordered pair of neighbouring treatments equally often (first-order carry-over balanced). For an even
  number of treatments t it is the classic single t x t square; for odd t it is the pair of squares (the
  square and its mirror image), 2t rows. For t = 3 that is all 6 orders.
- ``latin``: the cyclic latin square (row r = r, r+1, ..., mod t): positions balanced, neighbour pairs not.
- ``random``: the authors' independent shuffle per task, but seeded (``seed``) so it can be reproduced.
- ``fixed``: everyone gets ``order`` in every task (e.g. a pilot).

Allocation is by enrollment index i (0-based, the order of enrollment): a balanced design of R rows gives
task k the row ``(i + k * offset) mod R`` with ``offset = max(1, R // T)`` for T tasks. Every task's column
of allocations is a cyclic shift of the rows, so each task is balanced on its own after every block of R
participants (N = 18 with 6 Williams rows fills each (task, order) cell 3 times), and a participant's rows in
the T tasks are R // T apart, hence distinct whenever T <= R, so a participant's orders differ across tasks.

Blinding: the participant only ever sees "Treatment I / II / III" by position within the task
(``blinded_label``); the names stay with the experimenter and the database.
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

DESIGN_KINDS: tuple[str, ...] = ("williams", "latin", "random", "fixed")
ROMAN: tuple[str, ...] = ("I", "II", "III", "IV", "V", "VI", "VII", "VIII", "IX", "X", "XI", "XII")


@dataclass(frozen=True)
class DesignSpec:
    """The protocol's ``[design]`` table: kind, seed (random only) and order (fixed only, treatment names)."""

    kind: str = "williams"
    seed: int | None = None
    order: tuple[str, ...] | None = None


def roman(position: int) -> str:
    """The Roman numeral of a 0-based position: 0 -> "I"."""
    if not 0 <= position < len(ROMAN):
        raise ValueError(f"position {position} outside 0..{len(ROMAN) - 1}")
    return ROMAN[position]


def blinded_label(position: int) -> str:
    """What the participant sees for the treatment at 0-based ``position`` in a task: "Treatment I"."""
    return f"Treatment {roman(position)}"


def williams_rows(t: int) -> tuple[tuple[int, ...], ...]:
    """Williams design rows as treatment indices: t rows for even t, 2t (square + mirror) for odd t."""
    if t < 1:
        raise ValueError("a design needs at least one treatment")
    # First row 0, 1, t-1, 2, t-2, ...: its successive differences are all distinct mod t, which is what
    # makes every ordered neighbour pair occur once across the t cyclic shifts.
    first = [0]
    low, high = 1, t - 1
    while len(first) < t:
        first.append(low)
        low += 1
        if len(first) < t:
            first.append(high)
            high -= 1
    rows = [tuple((x + r) % t for x in first) for r in range(t)]
    if t % 2 == 1 and t > 1:
        rows += [tuple(reversed(row)) for row in rows]
    return tuple(rows)


def latin_rows(t: int) -> tuple[tuple[int, ...], ...]:
    """Cyclic latin square rows as treatment indices: row r = (r, r+1, ..., r+t-1) mod t."""
    if t < 1:
        raise ValueError("a design needs at least one treatment")
    return tuple(tuple((r + c) % t for c in range(t)) for r in range(t))


def design_rows(spec: DesignSpec, treatments: Sequence[str]) -> tuple[tuple[str, ...], ...]:
    """The design's rows as treatment-name orders; empty for ``random`` (it has no rows)."""
    names = tuple(treatments)
    if spec.kind == "williams":
        return tuple(tuple(names[i] for i in row) for row in williams_rows(len(names)))
    if spec.kind == "latin":
        return tuple(tuple(names[i] for i in row) for row in latin_rows(len(names)))
    if spec.kind == "fixed":
        if spec.order is None or sorted(spec.order) != sorted(names):
            raise ValueError(f"fixed design order {spec.order} is not a permutation of {names}")
        return (tuple(spec.order),)
    if spec.kind == "random":
        return ()
    raise ValueError(f"unknown design kind {spec.kind!r}; known: {', '.join(DESIGN_KINDS)}")


def task_offset(n_rows: int, n_tasks: int) -> int:
    """Row offset between consecutive tasks: ``max(1, n_rows // n_tasks)`` (see the module docstring)."""
    return max(1, n_rows // max(1, n_tasks))


def allocate(
    spec: DesignSpec, treatments: Sequence[str], tasks: Sequence[str], index: int
) -> dict[str, tuple[str, ...]]:
    """The treatment order per task for the participant with 0-based enrollment ``index``.

    Returns ``{task: (treatment, ...)}`` in the protocol's task order. Deterministic: the same spec,
    treatments, tasks and index always give the same allocation (``random`` is seeded per index and task).
    """
    if index < 0:
        raise ValueError(f"enrollment index must be >= 0, got {index}")
    names = tuple(treatments)
    if spec.kind == "random":
        if spec.seed is None:
            raise ValueError("a random design needs a seed")
        out = {}
        for k, task in enumerate(tasks):
            # One generator per (seed, participant, task): independent shuffles, reproducible one by one.
            rng = np.random.default_rng([spec.seed, index, k])
            out[task] = tuple(names[i] for i in rng.permutation(len(names)))
        return out
    rows = design_rows(spec, names)
    offset = task_offset(len(rows), len(tasks))
    return {task: rows[(index + k * offset) % len(rows)] for k, task in enumerate(tasks)}


@dataclass(frozen=True)
class TaskBalance:
    """Balance of one task's allocations.

    position_counts: treatment -> count per position (tuple, position 0 first). pair_counts: (first,
    next) -> how often ``next`` directly follows ``first``, for every ordered pair of distinct treatments.
    order_counts: order -> participants. flags: what is unbalanced, in words (empty when balanced).
    """

    task: str
    position_counts: dict[str, tuple[int, ...]]
    pair_counts: dict[tuple[str, str], int]
    order_counts: dict[tuple[str, ...], int]
    positions_balanced: bool
    pairs_balanced: bool
    flags: tuple[str, ...] = ()


@dataclass(frozen=True)
class DesignAudit:
    """The whole design's balance: per task, plus the block arithmetic.

    n: participants audited. n_rows: the design's rows (0 for random). next_block_n: the smallest multiple of
    n_rows >= n (None for random); missing: participants still needed to reach it. flags: every problem, in
    words, task flags included. in_progress: when every allocation is the design's own and only the last block
    is partial (its unequal counts are no problem: they even out when the block is complete), that in words;
    else None.
    """

    kind: str
    n: int
    n_rows: int
    tasks: tuple[TaskBalance, ...]
    next_block_n: int | None
    missing: int
    flags: tuple[str, ...] = field(default=())
    in_progress: str | None = None

    @property
    def balanced(self) -> bool:
        """Positions and neighbour pairs equal in every task now: no problem and no partial block."""
        return not self.flags and self.in_progress is None


def _all_equal(values: Sequence[int]) -> bool:
    return len(set(values)) <= 1


def audit(
    spec: DesignSpec,
    treatments: Sequence[str],
    tasks: Sequence[str],
    allocations: Sequence[Mapping[str, Sequence[str]]],
) -> DesignAudit:
    """Count positions, neighbour pairs and orders per task over ``allocations`` (one mapping per participant).

    Flags: a task whose positions or neighbour pairs are not all equal; a participant whose order is not a
    permutation of the treatments; N not a multiple of the design's rows (saying how many more participants
    complete the next balanced block); a random design (balance not guaranteed). When every allocation is the
    design's own (``allocate`` by enrollment index), a partial last block is no flag but ``in_progress``: its
    unequal counts are what any block shows before it is complete.
    """
    names = tuple(treatments)
    t = len(names)
    rows = design_rows(spec, names)
    n = len(allocations)
    # Allocations that are the design's own (by enrollment index) are balanced after every complete block, so
    # a partial last block is work in progress, not a problem.
    own = bool(rows) and all(
        {task: tuple(alloc.get(task, ())) for task in tasks} == allocate(spec, names, tasks, i)
        for i, alloc in enumerate(allocations)
    )
    partial = bool(rows) and n % len(rows) != 0
    flags: list[str] = []
    balances = []
    for task in tasks:
        positions = {name: [0] * t for name in names}
        pairs = {(a, b): 0 for a, b in itertools.permutations(names, 2)}
        orders: Counter[tuple[str, ...]] = Counter()
        task_flags: list[str] = []
        for i, alloc in enumerate(allocations):
            order = tuple(alloc.get(task, ()))
            if sorted(order) != sorted(names):
                task_flags.append(f"{task}: participant #{i + 1} has order {order}, not a permutation of {names}")
                continue
            orders[order] += 1
            for pos, name in enumerate(order):
                positions[name][pos] += 1
            for a, b in itertools.pairwise(order):
                pairs[(a, b)] += 1
        positions_ok = all(_all_equal(c) for c in positions.values())
        # Only a design whose rows balance carry-over can be expected to balance neighbour pairs.
        pairs_expected = spec.kind == "williams" and t > 1
        pairs_ok = _all_equal(list(pairs.values()))
        if not positions_ok and not (own and partial):
            spread = ", ".join(f"{name} {tuple(c)}" for name, c in positions.items())
            task_flags.append(f"{task}: positions unbalanced ({spread})")
        if pairs_expected and not pairs_ok and not (own and partial):
            lo, hi = min(pairs.values()), max(pairs.values())
            task_flags.append(f"{task}: neighbour pairs unbalanced (each pair occurs {lo} to {hi} times)")
        balances.append(
            TaskBalance(
                task=task,
                position_counts={name: tuple(c) for name, c in positions.items()},
                pair_counts=pairs,
                order_counts=dict(orders),
                positions_balanced=positions_ok,
                pairs_balanced=pairs_ok,
                flags=tuple(task_flags),
            )
        )
        flags.extend(task_flags)
    next_block: int | None = None
    missing = 0
    in_progress: str | None = None
    if rows:
        next_block = -(-n // len(rows)) * len(rows) if n else len(rows)
        missing = next_block - n
        if missing:
            more = (f"{missing} more participant{'s' if missing != 1 else ''} complete the next balanced block "
                    f"(N = {next_block})")
            if own:
                in_progress = (f"N = {n}: {n % len(rows)} of the {len(rows)} rows of the current block are "
                               f"allocated, as the design allocates them; {more}")
            else:
                flags.append(f"N = {n} is not a multiple of the design's {len(rows)} rows: {more}")
    else:
        flags.append("random design: balance is not guaranteed (use williams for a balanced study)")
    return DesignAudit(
        kind=spec.kind,
        n=n,
        n_rows=len(rows),
        tasks=tuple(balances),
        next_block_n=next_block,
        missing=missing,
        flags=tuple(flags),
        in_progress=in_progress,
    )

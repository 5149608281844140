"""Counterbalancing (design 3.2): Williams / latin / random / fixed designs, allocation by enrollment, audit."""

from __future__ import annotations

import itertools
from collections import Counter

import pytest

from study.design import (
    DesignSpec,
    allocate,
    audit,
    blinded_label,
    design_rows,
    latin_rows,
    task_offset,
    williams_rows,
)

TREATMENTS = ("teleop", "sag", "vosa")
TASKS = ("pick_and_place", "deceptive_grasping", "shelving")


def _position_counts(rows, t):
    return [[sum(1 for r in rows if r[p] == x) for p in range(t)] for x in range(t)]


def _pair_counts(rows):
    return Counter(pair for r in rows for pair in itertools.pairwise(r))


@pytest.mark.parametrize("t", [2, 3, 4, 5, 6, 7])
def test_williams_rows_balance_positions_and_neighbour_pairs(t):
    rows = williams_rows(t)
    assert len(rows) == (t if t % 2 == 0 else 2 * t)
    assert all(sorted(r) == list(range(t)) for r in rows)
    positions = _position_counts(rows, t)
    assert len({c for per in positions for c in per}) == 1
    pairs = _pair_counts(rows)
    assert set(pairs) == set(itertools.permutations(range(t), 2))
    assert len(set(pairs.values())) == 1


def test_williams_for_three_treatments_is_all_six_orders():
    assert sorted(williams_rows(3)) == sorted(itertools.permutations(range(3)))


def test_latin_balances_positions_but_not_neighbour_pairs():
    rows = latin_rows(3)
    assert len({c for per in _position_counts(rows, 3) for c in per}) == 1
    pairs = _pair_counts(rows)
    assert pairs[(0, 1)] == 2 and pairs[(1, 0)] == 0


def _allocations(spec, n):
    return [allocate(spec, TREATMENTS, TASKS, i) for i in range(n)]


@pytest.mark.parametrize("n", [6, 18, 36])
def test_williams_allocation_is_balanced_per_task(n):
    spec = DesignSpec("williams")
    allocs = _allocations(spec, n)
    result = audit(spec, TREATMENTS, TASKS, allocs)
    assert result.balanced, result.flags
    assert result.missing == 0 and result.next_block_n == n
    for balance in result.tasks:
        assert all(counts == (n // 3,) * 3 for counts in balance.position_counts.values())
        assert set(balance.pair_counts.values()) == {n // 3}
        # Every one of the 6 orders fills its (task, order) cell n / 6 times.
        assert len(balance.order_counts) == 6
        assert set(balance.order_counts.values()) == {n // 6}


def test_n18_fills_each_task_order_cell_three_times():
    allocs = _allocations(DesignSpec("williams"), 18)
    for task in TASKS:
        cells = Counter(a[task] for a in allocs)
        assert sorted(cells) == sorted(itertools.permutations(TREATMENTS))
        assert set(cells.values()) == {3}


def test_a_participants_orders_differ_across_tasks():
    for alloc in _allocations(DesignSpec("williams"), 18):
        orders = [alloc[t] for t in TASKS]
        assert len(set(orders)) == len(TASKS), alloc
    assert task_offset(6, 3) == 2


def test_a_partial_block_of_the_designs_own_allocations_is_in_progress_not_flagged():
    spec = DesignSpec("williams")
    result = audit(spec, TREATMENTS, TASKS, _allocations(spec, 7))
    assert not result.balanced and result.flags == ()  # not balanced yet, but nothing is wrong
    assert result.next_block_n == 12 and result.missing == 5
    assert result.in_progress is not None
    assert "5 more participants complete the next balanced block (N = 12)" in result.in_progress
    assert "1 of the 6 rows" in result.in_progress
    assert not result.tasks[0].positions_balanced  # the counts still say what they are


def test_a_partial_block_that_is_not_the_designs_is_flagged_unbalanced():
    spec = DesignSpec("williams")
    allocs = _allocations(spec, 7)
    allocs[5] = allocs[4]  # participant 6 given participant 5's orders: the first block itself is unbalanced
    result = audit(spec, TREATMENTS, TASKS, allocs)
    assert result.in_progress is None
    assert any("5 more participants complete the next balanced block (N = 12)" in f for f in result.flags)
    assert any("pick_and_place: positions unbalanced" in f for f in result.flags)


def test_audit_flags_an_order_that_is_not_a_permutation():
    spec = DesignSpec("williams")
    allocs = _allocations(spec, 6)
    allocs[2] = {**allocs[2], "shelving": ("sag", "sag", "vosa")}
    result = audit(spec, TREATMENTS, TASKS, allocs)
    assert any("participant #3" in f and "not a permutation" in f for f in result.flags)


def test_random_design_is_seeded_and_independent_per_task():
    spec = DesignSpec("random", seed=11)
    a = _allocations(spec, 30)
    assert a == _allocations(spec, 30)
    assert a != _allocations(DesignSpec("random", seed=12), 30)
    assert all(sorted(x[t]) == sorted(TREATMENTS) for x in a for t in TASKS)
    # Independent shuffles: not every participant gets one order for all tasks.
    assert any(len({x[t] for t in TASKS}) > 1 for x in a)
    result = audit(spec, TREATMENTS, TASKS, a)
    assert result.n_rows == 0 and any("random design" in f for f in result.flags)
    with pytest.raises(ValueError, match="seed"):
        allocate(DesignSpec("random"), TREATMENTS, TASKS, 0)


def test_fixed_and_latin_designs():
    fixed = DesignSpec("fixed", order=("vosa", "teleop", "sag"))
    assert {x[t] for x in _allocations(fixed, 5) for t in TASKS} == {("vosa", "teleop", "sag")}
    assert design_rows(DesignSpec("latin"), TREATMENTS) == (
        ("teleop", "sag", "vosa"),
        ("sag", "vosa", "teleop"),
        ("vosa", "teleop", "sag"),
    )
    latin = audit(DesignSpec("latin"), TREATMENTS, TASKS, _allocations(DesignSpec("latin"), 6))
    assert latin.balanced, latin.flags  # pairs are not expected of a latin square; positions are balanced
    with pytest.raises(ValueError):
        design_rows(DesignSpec("fixed", order=("vosa", "sag")), TREATMENTS)


def test_blinded_labels_by_position():
    assert [blinded_label(i) for i in range(3)] == ["Treatment I", "Treatment II", "Treatment III"]
    with pytest.raises(ValueError):
        blinded_label(-1)

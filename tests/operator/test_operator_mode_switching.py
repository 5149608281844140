"""The mode-switching share (study.mode_switching) from a study database, against hand-computed pauses."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from study.errors import UserError
from study.mode_switching import HERLANT_2016_SHARE, mode_switch_share, switch_pauses
from study.protocol import load_protocol
from study.storage import StudyStore

REPO = Path(__file__).resolve().parents[2]


def _rows(pattern: list[tuple[float, str, bool]]) -> list[dict]:
    return [{"t": t, "mode": m, "uh_x": 1.0 if pushed else 0.0, "uh_y": 0.0, "uh_z": 0.0} for t, m, pushed in pattern]


def test_a_pause_runs_from_the_last_input_before_a_switch_to_the_first_after_it() -> None:
    rows = _rows([(0.0, "xy", True), (0.1, "xy", True), (0.2, "xy", False), (0.3, "z", False), (0.4, "z", False),
                  (0.5, "z", True), (0.6, "z", True)])
    assert switch_pauses(rows) == (1, pytest.approx(0.4))  # 0.1 -> 0.5
    # Two presses of B in one pause count the pause once; a switch at the end counts up to the last sample.
    rows = _rows([(0.0, "xy", True), (0.1, "z", False), (0.2, "xy", False), (0.3, "xy", True), (0.4, "xy", False),
                  (0.5, "z", False), (0.7, "z", False)])
    assert switch_pauses(rows) == (3, pytest.approx(0.3 + 0.4))
    assert switch_pauses([]) == (0, 0.0)


def test_a_gripper_action_or_the_robots_homing_in_a_pause_is_not_switching_time() -> None:
    def rows(pattern: list[tuple[float, str, bool, bool, bool]]) -> list[dict]:
        return [{"t": t, "mode": m, "uh_x": 1.0 if pushed else 0.0, "uh_y": 0.0, "uh_z": 0.0, "gripper_closed": g,
                 "homing": h} for t, m, pushed, g, h in pattern]

    # Pushed until 0.1 s, the gripper closes at 0.5 s (the trigger), B at 0.8 s, pushes again at 1.0 s: the
    # switch took 0.5 -> 1.0 s, not 0.1 -> 1.0 s.
    closing = rows([(0.0, "xy", True, False, False), (0.1, "xy", True, False, False), (0.3, "xy", False, False, False),
                    (0.5, "xy", False, True, False), (0.8, "z", False, True, False), (1.0, "z", True, True, False)])
    assert switch_pauses(closing) == (1, pytest.approx(0.5))
    # Released, the robot homes until 5.0 s; B at 5.5 s, a push at 6.0 s: 5.0 -> 6.0 s.
    homing = rows([(0.0, "z", True, True, False), (0.2, "z", False, False, False), (1.0, "z", False, False, True),
                   (5.0, "z", False, False, True), (5.5, "xy", False, False, False), (6.0, "xy", True, False, False)])
    assert switch_pauses(homing) == (1, pytest.approx(1.0))
    # After the switch, a gripper action before the next push ends the pause too.
    opening = rows([(0.0, "xy", True, True, False), (0.4, "z", False, True, False), (0.7, "z", False, False, False),
                    (2.0, "z", True, False, False)])
    assert switch_pauses(opening) == (1, pytest.approx(0.7))
    # Without the gripper and homing columns (an older database's rows), pushes alone bound a pause, as before.
    bare = [{k: v for k, v in r.items() if k not in ("gripper_closed", "homing")} for r in closing]
    assert switch_pauses(bare) == (1, pytest.approx(0.9))


def test_share_is_pauses_over_the_treatments_attempt_time(tmp_path: Path) -> None:
    db = tmp_path / "study.db"
    with StudyStore.create(db, load_protocol(REPO / "protocols" / "paper.toml")) as store:
        store.enroll("S01", simulated=True)
        teleop = store.begin_attempt("S01", "pick_and_place", "teleop", started_at=0.0)
        with store.trajectory_writer(teleop) as w:
            for i, (mode, pushed) in enumerate([("xy", True)] * 5 + [("z", False)] * 5 + [("z", True)] * 10):
                w.append({"time": 0.1 * i, "ee_position": np.zeros(3), "u_h": np.array([float(pushed), 0, 0]),
                          "mode": mode})
        store.finish_attempt(teleop, "success", "", {"completion_time_s": 4.0})
        sag = store.begin_attempt("S01", "pick_and_place", "sag", started_at=10.0)
        with store.trajectory_writer(sag) as w:
            w.append({"time": 0.0, "mode": "xy", "u_h": np.zeros(3)})
            w.append({"time": 5.0, "mode": "z", "u_h": np.zeros(3)})
        store.finish_attempt(sag, "success", "", {"completion_time_s": 5.0})
    share = mode_switch_share(db)
    assert (share.attempts, share.switches) == (1, 1)  # the SAG attempt is not Teleop's
    assert share.pause_s == pytest.approx(0.6)  # last input at 0.4 s, next at 1.0 s
    assert share.share == pytest.approx(0.6 / 4.0)
    assert mode_switch_share(db, treatment="sag").pause_s == pytest.approx(5.0)
    assert 0.0 < HERLANT_2016_SHARE < 1.0
    with pytest.raises(UserError, match="no such study database"):
        mode_switch_share(tmp_path / "missing.db")

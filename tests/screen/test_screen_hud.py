"""The heads-up display, drawn with pygame on the dummy video driver: mode, gripper, time, blinding, waiting."""

from __future__ import annotations

import numpy as np

from study.inputs.scripted import ScriptedDevice, parse_script
from study.protocol import Viewer
from study.screen.hud import MODE_COLOURS, MODE_XY, MODE_Z, WAITING, HudPainter, HudState, hud_text
from study.screen.window import WindowConfig
from study.trial import run_attempt
from tests.study_run.doubles import SpyWorld, TeleopPolicy, diagnostics, reach_scene
from vosa.assistance import AssistanceInput, AssistanceOutput

TREATMENT_NAMES = ("teleop", "sag", "vosa", "Teleop", "SAG", "VOSA")
ALPHA = 0.73
GOAL = np.array([0.613, 0.482, 0.05])


class DiagnosingPolicy(TeleopPolicy):
    """Teleop motion with the diagnostics an assisted treatment reports: alpha and a predicted goal."""

    def step(self, inp: AssistanceInput) -> AssistanceOutput:
        out = super().step(inp)
        d = diagnostics(phase="grasping", alpha=ALPHA, predicted_index=0, predicted_goal=GOAL, goals=GOAL[None, :],
                        confidences=np.array([0.9]), u_h=out.diagnostics.u_h)  # fmt: skip
        return AssistanceOutput(out.velocity, out.gripper, out.go_home, d)


def _attempt(screen, script: str, seconds: float = 1.5):
    device = ScriptedDevice(parse_script(script))
    display = screen.attempt_display()
    with device:
        result = run_attempt(SpyWorld(), device, DiagnosingPolicy(), reach_scene(), control_rate_hz=10.0,
                             perception_rate_hz=2.0, time_limit_s=seconds, on_sample=lambda row: None,
                             on_intents=lambda t, s: None, display=display, label="Treatment II",
                             instructions="Grasp the can and lift it.")  # fmt: skip
    display.close()
    return result


def _colour_pixels(surface, colour) -> int:
    import pygame

    rgb = pygame.surfarray.array3d(surface)
    return int(np.all(rgb == np.array(colour), axis=-1).sum())


def test_the_display_shows_the_mode_change_after_b(recording_screen, pygame):
    _attempt(recording_screen, "0.0, stick=(0,-1)\n0.5, press=B\n0.8, close\n")
    running = [s for s in recording_screen.shown if not s.waiting]
    assert running[0].mode == MODE_XY and running[-1].mode == MODE_Z
    assert not running[0].gripper_closed and running[-1].gripper_closed
    before, after = running[0], running[-1]
    painter = HudPainter(pygame)
    surface = pygame.Surface((960, 640))
    painter.draw(surface, before, None)
    blue_before, orange_before = (_colour_pixels(surface, MODE_COLOURS[m]) for m in (MODE_XY, MODE_Z))
    painter.draw(surface, after, None)
    blue_after, orange_after = (_colour_pixels(surface, MODE_COLOURS[m]) for m in (MODE_XY, MODE_Z))
    # The mode's colour fills a large part of the screen (a fifth at least) and changes with B.
    assert blue_before > 0.2 * 960 * 640 and orange_before == 0
    assert orange_after > 0.2 * 960 * 640 and blue_after == 0
    assert "Z  (up-down)" in hud_text(after) and "X-Y  (forward-back, left-right)" in hud_text(before)
    assert "CLOSED" in hud_text(after) and "OPEN" in hud_text(before)


def test_the_mode_box_beside_the_view_changes_colour_too(pygame):
    painter = HudPainter(pygame)
    surface = pygame.Surface((960, 640))
    view = pygame.Surface((960, 640 - 91 - 58))
    view.fill((178, 178, 204))
    for mode, other in ((MODE_XY, MODE_Z), (MODE_Z, MODE_XY)):
        painter.draw(surface, HudState(label="Treatment I", mode=mode, waiting=False, time_limit_s=240), view)
        assert _colour_pixels(surface, MODE_COLOURS[mode]) > 10_000
        assert _colour_pixels(surface, MODE_COLOURS[other]) == 0


def test_time_label_instruction_and_keys_are_shown(recording_screen):
    _attempt(recording_screen, "0.0, stick=(0,-1)\n", seconds=2.5)
    last = [s for s in recording_screen.shown if not s.waiting][-1]
    text = hud_text(last)
    assert "Treatment II" in text and "Time 2 s of 2.5 s" in text
    assert "Grasp the can and lift it." in text and "keys: I J K L: 1 cm step" in text


def test_the_display_never_reveals_the_treatment(recording_screen):
    _attempt(recording_screen, "0.0, stick=(0,-1)\n0.5, press=B\n0.8, close\n")
    shown = " | ".join(line for state in recording_screen.shown for line in hud_text(state))
    assert "Treatment II" in shown
    for word in (*TREATMENT_NAMES, "alpha", "goal", "confidence", "0.73", "0.61", "0.48"):
        assert word not in shown, word
    assert not any(word.lower() in WindowConfig(Viewer()).title.lower() for word in TREATMENT_NAMES)
    # Nothing the display is given could carry them either.
    assert not {"alpha", "predicted_goal", "goals", "treatment", "phase"} & set(HudState.__dataclass_fields__)


def test_between_attempts_it_says_waiting_for_the_experimenter(recording_screen, pygame):
    _attempt(recording_screen, "")
    assert recording_screen.shown[-1].waiting and WAITING in hud_text(recording_screen.shown[-1])
    painter = HudPainter(pygame)
    surface = pygame.Surface((640, 480))
    painter.draw(surface, recording_screen.shown[-1], None)
    assert _colour_pixels(surface, MODE_COLOURS[MODE_XY]) == 0  # no mode while waiting


def test_the_experimenter_is_asked_only_after_the_coming_scene_is_shown(recording_screen):
    from study.screen.screen import SceneWhileWaiting
    from study.session import Decision, Step, StepKind

    step = Step("practice/p1/teleop/attempt", StepKind.ATTEMPT, "practice", "p1", "teleop", 0, "Practice 1 of 4")
    scene = reach_scene()
    order: list[str] = []
    previews: list[tuple[object, str, str]] = []

    class Asked:
        def before_attempt(self, step, attempt_number, interrupted=0):
            order.append("asked")
            return Decision.START

        def after_failure(self, step, result, can_retry):
            return Decision.RETRY

    def preview(scene, label="", instructions=""):
        order.append("shown")
        previews.append((scene, label, instructions))
        type(recording_screen).preview(recording_screen, scene, label, instructions)

    recording_screen.preview = preview
    experimenter = SceneWhileWaiting(Asked(), recording_screen, lambda s: scene, lambda s: "Grasp the can.")
    assert experimenter.before_attempt(step, 1) is Decision.START
    assert experimenter.after_failure(step, None, True) is Decision.RETRY
    assert order == ["shown", "asked"] and previews == [(scene, "Practice 1 of 4", "Grasp the can.")]
    shown = recording_screen.shown[-1]
    assert shown.waiting and "Grasp the can." in hud_text(shown) and "Practice 1 of 4" in hud_text(shown)

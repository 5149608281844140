"""The participant's heads-up display, drawn with pygame on any surface (a window, or an image in tests).

It shows only what the participant needs and may know: the blinded label ("Treatment II", "Practice 1 of
4"), the active mode (x-y or z), large and colour-coded, the gripper's state, the time used and the limit,
the task's instruction, the keys (keyboard input) and, between attempts, "Waiting for the experimenter".
Never a treatment's name, alpha, a predicted goal or any goal: ``HudState`` has no field that could carry
them, and ``hud_text`` is every string the display draws (a test checks it).

Layout (pixels, for any window size): a band across the top (label, mode, gripper, time), the view below it,
a band across the bottom (instruction, keys). Without a view (the real arm) the mode fills the middle.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from types import ModuleType
from typing import Any

MODE_XY = "xy"
MODE_Z = "z"
# Colour-coded modes (RGB): blue for the table plane, orange for up-down; the text says it too, for
# participants who do not tell the colours apart.
MODE_COLOURS = {MODE_XY: (30, 110, 230), MODE_Z: (235, 130, 20)}
MODE_WORDS = {MODE_XY: "X-Y  (forward-back, left-right)", MODE_Z: "Z  (up-down)"}
MODE_SHORT = {MODE_XY: "X-Y", MODE_Z: "Z"}
BAND = (28, 30, 36)
TEXT = (240, 240, 240)
DIM = (170, 175, 185)
GRIPPER_COLOURS = {False: (90, 200, 110), True: (230, 70, 60)}
WAITING = "Waiting for the experimenter"


def import_pygame() -> ModuleType:
    """pygame, imported without its console banner (the experimenter's terminal stays clean)."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    return pygame


@dataclass(frozen=True)
class HudState:
    """What the heads-up display shows. label: the blinded label. mode: ``MODE_XY`` or ``MODE_Z``.
    gripper_closed: the gripper's state. elapsed_s / time_limit_s: seconds used and allowed (0: no attempt).
    instructions: the task's instruction. keys: the key legend (keyboard input; "" otherwise). waiting: between
    attempts. message: a short notice for the participant (e.g. the controller was lost)."""

    label: str = ""
    mode: str = MODE_XY
    gripper_closed: bool = False
    elapsed_s: float = 0.0
    time_limit_s: float = 0.0
    instructions: str = ""
    keys: str = ""
    waiting: bool = True
    message: str = ""


def time_text(state: HudState) -> str:
    """ "Time 12 s of 240 s" (whole seconds; the limit only when there is one)."""
    used = f"Time {int(state.elapsed_s)} s"
    return f"{used} of {state.time_limit_s:g} s" if state.time_limit_s > 0 else used


def hud_text(state: HudState) -> list[str]:
    """Every string the display draws for ``state``, in drawing order."""
    if state.waiting:
        lines = [state.label, WAITING] if state.label else [WAITING]
        return [*lines, *([state.message] if state.message else []), *([state.keys] if state.keys else [])]
    lines = [state.label, "Mode", MODE_WORDS[state.mode], "Gripper", "CLOSED" if state.gripper_closed else "OPEN",
             time_text(state)]  # fmt: skip
    if state.message:
        lines.append(state.message)
    if state.instructions:
        lines.append(state.instructions)
    if state.keys:
        lines.append(state.keys)
    return lines


def band_heights(height: int) -> tuple[int, int]:
    """(top, bottom) band heights in pixels for a window ``height`` pixels high; the view is what is left."""
    return max(70, height // 7), max(44, height // 11)


def view_size(width: int, height: int) -> tuple[int, int]:
    """The participant's view's size in pixels inside a ``width`` x ``height`` window."""
    top, bottom = band_heights(height)
    return width, height - top - bottom


class HudPainter:
    """Draws ``HudState`` on a pygame surface; fonts are made once per surface height."""

    def __init__(self, pygame: ModuleType) -> None:
        self.pg = pygame
        pygame.font.init()
        self._fonts: dict[int, Any] = {}

    def _font(self, size: int) -> Any:
        if size not in self._fonts:
            self._fonts[size] = self.pg.font.Font(None, size)
        return self._fonts[size]

    def bands(self, width: int, height: int) -> tuple[Any, Any, Any]:
        """(top band, view area, bottom band) as pygame Rects for a ``width`` x ``height`` surface."""
        rect = self.pg.Rect
        top_h, bottom_h = band_heights(height)
        return (rect(0, 0, width, top_h), rect(0, top_h, width, height - top_h - bottom_h),
                rect(0, height - bottom_h, width, bottom_h))  # fmt: skip

    def _text(
        self,
        surface: Any,
        text: str,
        size: int,
        colour: tuple[int, int, int],
        at: tuple[int, int],
        anchor: str = "midleft",
        max_width: int | None = None,
    ) -> Any:
        font = self._font(size)
        while max_width is not None and size > 12 and font.size(text)[0] > max_width:
            size -= 2
            font = self._font(size)
        image = font.render(text, True, colour)
        box = image.get_rect(**{anchor: at})
        surface.blit(image, box)
        return box

    def draw(self, surface: Any, state: HudState, view: Any | None = None) -> None:
        """Draw ``state`` on ``surface``; ``view``: the participant's view (a surface the size of the view area),
        or None (the real arm: no view, the mode large in the middle)."""
        pg = self.pg
        w, h = surface.get_size()
        top, middle, bottom = self.bands(w, h)
        surface.fill(BAND)
        if view is not None:
            surface.blit(view, middle.topleft)
        th = top.height
        if state.label:
            self._text(surface, state.label, int(th * 0.42), TEXT, (16, top.centery), max_width=w // 4)
        if state.waiting:
            if view is not None:
                shade = pg.Surface(middle.size, pg.SRCALPHA)
                shade.fill((0, 0, 0, 150))
                surface.blit(shade, middle.topleft)
            self._text(surface, WAITING, max(24, h // 12), TEXT, middle.center, "center", max_width=w - 40)
            if state.message:
                self._text(surface, state.message, max(18, h // 22), DIM,
                           (middle.centerx, middle.centery + h // 10), "center", max_width=w - 40)  # fmt: skip
        else:
            colour = MODE_COLOURS[state.mode]
            box = pg.Rect(0, 0, int(w * 0.30), int(th * 0.82))
            box.center = (int(w * 0.45), top.centery)
            pg.draw.rect(surface, colour, box, border_radius=10)
            self._text(surface, "Mode", int(th * 0.24), TEXT, (box.x + 10, box.y + int(th * 0.16)))
            self._text(surface, MODE_SHORT[state.mode], int(th * 0.62), TEXT, (box.centerx + 10, box.centery + 4),
                       "center", max_width=box.width - 70)  # fmt: skip
            gx = int(w * 0.64)
            self._text(surface, "Gripper", int(th * 0.24), DIM, (gx, top.centery - int(th * 0.2)))
            self._text(surface, "CLOSED" if state.gripper_closed else "OPEN", int(th * 0.40),
                       GRIPPER_COLOURS[state.gripper_closed], (gx, top.centery + int(th * 0.14)))  # fmt: skip
            self._text(surface, time_text(state), int(th * 0.32), TEXT, (w - 16, top.centery), "midright",
                       max_width=int(w * 0.17))  # fmt: skip
            if view is None:
                big = pg.Rect(0, 0, int(w * 0.7), int(middle.height * 0.6))
                big.center = middle.center
                pg.draw.rect(surface, colour, big, border_radius=24)
                self._text(surface, MODE_WORDS[state.mode], max(28, middle.height // 6), TEXT, big.center, "center",
                           max_width=big.width - 40)  # fmt: skip
            if state.message:
                self._text(surface, state.message, max(20, h // 20), (255, 220, 90),
                           (middle.centerx, middle.y + 30), "center", max_width=w - 40)  # fmt: skip
            if state.instructions:
                self._text(surface, state.instructions, int(bottom.height * 0.42), TEXT,
                           (16, bottom.y + bottom.height // 3), max_width=w - 32)  # fmt: skip
        if state.keys:
            self._text(surface, state.keys, int(bottom.height * 0.34), DIM, (16, bottom.y + (bottom.height * 3) // 4),
                       max_width=w - 32)  # fmt: skip

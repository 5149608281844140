"""The participant's heads-up display, drawn with pygame on any surface (a window, or an image in tests).

It shows only what the participant needs and may know: the blinded label ("Treatment II", "Practice 1 of
4"), the active mode (x-y or z), large and colour-coded, the gripper's state, the time used and the limit,
the task's instruction, the keys (keyboard input) and, between attempts, "Waiting for the experimenter"
over the scene of the attempt to come, still, with its instruction.
Never a treatment's name, alpha, a predicted goal or any goal: ``HudState`` has no field that could carry
them, and ``hud_text`` is every string the display draws (a test checks it).

Layout (pixels, for any window size): a band across the top (label, mode, gripper, time), the view below it,
a band across the bottom (instruction, keys). The main view fills the middle; with a second view (the
protocol's ``[viewer] inset``) the main view leaves the right ``INSET_FRACTION`` of the width to a column
with the second view at its top under its caption. Without a view (the real arm) the mode fills the middle.
Between attempts the view stays, still and shaded, under "Waiting for the experimenter".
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
Box = tuple[int, int, int, int]  # x, y, width, height in pixels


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
        extra = [text for text in (state.message, state.instructions, state.keys) if text]
        return [*lines, *extra]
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


INSET_FRACTION = 0.30  # of the window's width: the second view's column
INSET_ASPECT = 4 / 3  # the second view's width over its height


def view_rects(width: int, height: int, inset: bool) -> tuple[Box, Box | None]:
    """(x, y, w, h) in pixels of the main view and of the second view (None without one) in a ``width`` x
    ``height`` window."""
    top, bottom = band_heights(height)
    middle = height - top - bottom
    if not inset:
        return (0, top, width, middle), None
    column = round(width * INSET_FRACTION)
    caption = inset_caption_height(height)
    pad = max(4, width // 160)
    inset_w = column - 2 * pad
    inset_h = max(16, min(middle - caption - pad, round(inset_w / INSET_ASPECT)))
    return (0, top, width - column, middle), (width - column + pad, top + caption, inset_w, inset_h)


def inset_caption_height(height: int) -> int:
    """Pixels above the second view for its caption ("Seen from above")."""
    return max(22, height // 22)


def view_size(width: int, height: int, inset: bool = False) -> tuple[int, int]:
    """The participant's main view's size in pixels inside a ``width`` x ``height`` window."""
    main, _ = view_rects(width, height, inset)
    return main[2], main[3]


def inset_size(width: int, height: int) -> tuple[int, int]:
    """The second view's size in pixels inside a ``width`` x ``height`` window."""
    _, second = view_rects(width, height, True)
    assert second is not None
    return second[2], second[3]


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

    def draw(
        self, surface: Any, state: HudState, view: Any | None = None, inset: Any | None = None, caption: str = ""
    ) -> None:
        """Draw ``state`` on ``surface``; ``view``: the participant's main view (a surface of ``view_size``), or
        None (the real arm: no view, the mode large in the middle); ``inset``: the second view (a surface of
        ``inset_size``) or None, under its ``caption``."""
        pg = self.pg
        w, h = surface.get_size()
        top, middle, bottom = self.bands(w, h)
        surface.fill(BAND)
        main_box, inset_box = view_rects(w, h, inset is not None)
        if view is not None:
            surface.blit(view, main_box[:2])
        if inset is not None and inset_box is not None:
            surface.blit(inset, inset_box[:2])
            pg.draw.rect(surface, DIM, pg.Rect(inset_box).inflate(2, 2), width=1)
            if caption:
                self._text(surface, caption, int(inset_caption_height(h) * 0.8), DIM,
                           (inset_box[0], inset_box[1] - inset_caption_height(h) // 2),
                           max_width=inset_box[2])  # fmt: skip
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
            if state.instructions:  # what the coming attempt asks, under the scene it starts in
                self._text(surface, state.instructions, int(bottom.height * 0.42), TEXT,
                           (16, bottom.y + bottom.height // 3), max_width=w - 32)  # fmt: skip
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

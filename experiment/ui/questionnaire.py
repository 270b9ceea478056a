"""On-screen questionnaire widgets and their logic: semantic differential, continuum line, categorical rating.

One :class:`Form` is one instrument on one page, in the order and pole sides of a
:class:`~experiment.ui.answers.Presentation`. It takes pygame events with the time they were handled
(``time.monotonic()`` s) and produces :class:`~experiment.ui.answers.Answer` records.

Input:
* mouse: click a box / an option / a point on the line (dragging the continuum marker moves it); "Continue".
* keyboard: Tab / Shift+Tab move the focus (items, then "Continue"); Up / Down also move it, except in a
  categorical item where they move the choice; Left / Right change the focused item (a semantic differential or
  the continuum with nothing chosen yet starts at the middle, so the first key press is the participant's own
  act); digits 1..9 pick a box / option by its shown position (the focus stays: Tab moves on);
  Shift+Left/Right moves the continuum by 10; Enter submits. The page's footer says so.
* an instrument that may be skipped (``required: false``) submitted with empty items asks once ("N item(s) left
  empty: Continue again to skip them"); the second submit records them as skipped (value None,
  ``skip_confirmed``).
* the page's title is the instrument's neutral ``participant_title`` ("Questions"), never the construct.

The continuum shows no marker until the participant places it, so the line's start never counts as an answer.
A required instrument cannot be submitted with an unanswered item (the page says so and marks the items).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pygame

from experiment.protocol.instruments import Instrument
from experiment.ui.answers import Answer, Presentation, poles_shown, to_item_value
from experiment.ui.render import Renderer, wrap

_BOX = 44  # semantic-differential box side (px)
KEY_HELP = {  # the keyboard line at the bottom of every questionnaire page
    "semantic_differential": "Click a box, or: Tab next item, 1-5 or Left/Right choose, Enter continue",
    "continuum": "Click or drag on the line, or: Left/Right move the mark (Shift: by 10), Enter continue",
    "categorical": "Click an answer, or: digits or Up/Down choose, Enter continue",
}
_PITCH = 72  # distance between box centres (px)


@dataclass
class _ItemState:
    item_id: str
    flipped: bool
    left: str
    right: str
    shown_value: float | None = None  # as on screen (min = the pole shown on the left)
    last_t: float | None = None
    history: list[tuple[float, float]] = field(default_factory=list)  # (t since onset, item-orientation value)
    row: pygame.Rect = field(default_factory=pygame.Rect)  # the item's whole row
    boxes: list[pygame.Rect] = field(default_factory=list)  # SD boxes / categorical option buttons
    line: tuple[int, int, int] = (0, 0, 0)  # continuum: x0, x1, y


class Form:
    """One instrument on one page; ``handle(event, now)`` until ``done``, then ``answers()``."""

    def __init__(
        self,
        instrument: Instrument,
        presentation: Presentation,
        size: tuple[int, int],
        onset: float,
        continuum_px: int = 640,
    ) -> None:
        self.inst = instrument
        self.pres = presentation
        self.size = size
        self.onset = onset  # s, time.monotonic() when the page was first shown
        self.continuum_px = continuum_px
        self.items = [
            _ItemState(i, presentation.flipped.get(i, False), *poles_shown(instrument, i, presentation.flipped.get(i)))
            for i in presentation.order
        ]
        self.focus = 0  # index into items; len(items) = the Continue button
        self.done = False
        self.submitted_at: float | None = None
        self.refused = 0  # submit attempts refused because required items were missing
        self.skip_asked = False  # an optional instrument submitted with empty items asked for confirmation
        self.skip_confirmed = False  # ... and the participant confirmed: those items are recorded as skipped
        self.dragging: int | None = None
        self.button = pygame.Rect(0, 0, 240, 60)
        self._layout()

    # --- geometry ------------------------------------------------------------------------------------------
    def _layout(self) -> None:
        w, h = self.size
        n = len(self.items)
        top, bottom = int(h * 0.34), int(h * 0.80)
        rh = (bottom - top) // max(n, 1)
        lo, hi = self.inst.bounds
        for k, it in enumerate(self.items):
            it.row = pygame.Rect(int(w * 0.06), top + k * rh, int(w * 0.88), rh)
            cy = it.row.centery
            if self.inst.type == "semantic_differential":
                m = int(hi - lo) + 1
                x0 = w // 2 - (m - 1) * _PITCH // 2
                it.boxes = [pygame.Rect(0, 0, _BOX, _BOX) for _ in range(m)]
                for j, b in enumerate(it.boxes):
                    b.center = (x0 + j * _PITCH, cy)
            elif self.inst.type == "continuum":
                length = min(self.continuum_px, int(w * 0.6))
                it.line = (w // 2 - length // 2, w // 2 + length // 2, cy - 10)
            else:
                opts = self.inst.options
                bh = max(24, min(56, rh // len(opts) - 8))
                y0 = cy - (len(opts) * (bh + 8) - 8) // 2
                it.boxes = [
                    pygame.Rect(w // 2 - int(w * 0.22), y0 + j * (bh + 8), int(w * 0.44), bh) for j in range(len(opts))
                ]
        self.button.center = (w // 2, int(h * 0.89))

    def box_center(self, item_id: str, shown_index: int) -> tuple[int, int]:
        """Pixel centre of a box / option (0-based, as shown left to right / top to bottom): for scripted input."""
        return self.items[self._index(item_id)].boxes[shown_index].center

    def line_point(self, item_id: str, shown_value: float) -> tuple[int, int]:
        """Pixel on the continuum line where the shown value ``shown_value`` (min = shown left end) lies."""
        x0, x1, y = self.items[self._index(item_id)].line
        lo, hi = self.inst.bounds
        return (round(x0 + (shown_value - lo) / (hi - lo) * (x1 - x0)), y)

    def _index(self, item_id: str) -> int:
        return next(k for k, it in enumerate(self.items) if it.item_id == item_id)

    # --- state -------------------------------------------------------------------------------------------
    def answered(self, k: int) -> bool:
        return self.items[k].shown_value is not None

    def complete(self) -> bool:
        """True when the page may be submitted (a required instrument needs every item)."""
        return (not self.inst.required) or all(self.answered(k) for k in range(len(self.items)))

    def _set(self, k: int, shown_value: float, now: float) -> None:
        lo, hi = self.inst.bounds
        it = self.items[k]
        if self.inst.type == "continuum":
            shown_value = round(min(max(shown_value, lo), hi), 1)
        it.shown_value = float(shown_value)
        it.last_t = now
        it.history.append((now - self.onset, self._item_value(it)))

    def _item_value(self, it: _ItemState) -> float:
        assert it.shown_value is not None
        if self.inst.type == "categorical":
            return it.shown_value
        return to_item_value(self.inst, it.shown_value, it.flipped)

    def _submit(self, now: float) -> None:
        if not self.complete():
            self.refused += 1
            return
        empty = [k for k in range(len(self.items)) if not self.answered(k)]
        if empty and not self.skip_asked:
            self.skip_asked = True  # ask once; the next submit confirms
            return
        self.skip_confirmed = bool(empty)
        self.done = True
        self.submitted_at = now

    def answers(self) -> list[Answer]:
        """The answers, one per item in the instrument's file order."""
        order = list(self.pres.order)
        out: dict[str, Answer] = {}
        for k, it in enumerate(self.items):
            out[it.item_id] = Answer(
                instrument=self.inst.id,
                item=it.item_id,
                value=None if it.shown_value is None else self._item_value(it),
                shown={
                    "position": k,
                    "flipped": it.flipped,
                    "order": order,
                    "medium": "screen",
                    "left": it.left,
                    "right": it.right,
                },
                rt_s=None if it.last_t is None else round(it.last_t - self.onset, 6),
                history=list(it.history),
            )
        return [out[i.id] for i in self.inst.items]

    # --- input ---------------------------------------------------------------------------------------------
    def handle(self, event: pygame.event.Event, now: float) -> None:
        """Apply one pygame event handled at ``now`` (time.monotonic() s)."""
        if self.done:
            return
        if event.type == pygame.MOUSEBUTTONDOWN and event.button == 1:
            self._click(event.pos, now)
        elif event.type == pygame.MOUSEMOTION and self.dragging is not None:
            self._on_line(self.dragging, event.pos[0], now)
        elif event.type == pygame.MOUSEBUTTONUP and event.button == 1:
            self.dragging = None
        elif event.type == pygame.KEYDOWN:
            self._key(event, now)

    def _on_line(self, k: int, x: int, now: float) -> None:
        x0, x1, _ = self.items[k].line
        lo, hi = self.inst.bounds
        self._set(k, lo + (min(max(x, x0), x1) - x0) / (x1 - x0) * (hi - lo), now)

    def _click(self, pos: tuple[int, int], now: float) -> None:
        if self.button.collidepoint(pos):
            self._submit(now)
            return
        for k, it in enumerate(self.items):
            if self.inst.type == "continuum":
                x0, x1, y = it.line
                if x0 - 12 <= pos[0] <= x1 + 12 and abs(pos[1] - y) <= 22:
                    self.focus = k
                    self.dragging = k
                    self._on_line(k, pos[0], now)
                    return
            else:
                for j, b in enumerate(it.boxes):
                    if b.inflate(10, 10).collidepoint(pos):
                        self.focus = k
                        self._choose(k, j, now)
                        return

    def _choose(self, k: int, j: int, now: float) -> None:
        """Pick shown box/option ``j`` (0-based) of item ``k``."""
        lo, _ = self.inst.bounds
        if self.inst.type == "categorical":
            self._set(k, float(self.inst.options[j].value), now)
        else:
            self._set(k, lo + j, now)

    def _shown_index(self, k: int) -> int | None:
        v = self.items[k].shown_value
        if v is None:
            return None
        if self.inst.type == "categorical":
            return [o.value for o in self.inst.options].index(int(v))
        return int(v - self.inst.bounds[0])

    def _key(self, event: pygame.event.Event, now: float) -> None:
        key, shift = event.key, bool(event.mod & pygame.KMOD_SHIFT)
        n = len(self.items)
        if key in (pygame.K_RETURN, pygame.K_KP_ENTER):
            self._submit(now)
            return
        if key == pygame.K_TAB:
            self.focus = (self.focus + (-1 if shift else 1)) % (n + 1)
            return
        if self.focus >= n:
            if key == pygame.K_SPACE:
                self._submit(now)
            elif key == pygame.K_UP:
                self.focus = n - 1
            return
        k, t = self.focus, self.inst.type
        if key in (pygame.K_UP, pygame.K_DOWN):
            step = -1 if key == pygame.K_UP else 1
            if t == "categorical":
                j = self._shown_index(k)
                m = len(self.inst.options)
                self._choose(k, (0 if step > 0 else m - 1) if j is None else min(max(j + step, 0), m - 1), now)
            else:
                self.focus = min(max(k + step, 0), n)
            return
        if key in (pygame.K_LEFT, pygame.K_RIGHT) and t != "categorical":
            step = -1 if key == pygame.K_LEFT else 1
            lo, hi = self.inst.bounds
            v = self.items[k].shown_value
            if v is None:
                self._set(k, (lo + hi) / 2 if t == "continuum" else round((lo + hi) / 2), now)
            elif t == "continuum":
                self._set(k, v + step * (10 if shift else 1), now)
            else:
                self._set(k, min(max(v + step, lo), hi), now)
            return
        if pygame.K_1 <= key <= pygame.K_9 or pygame.K_KP1 <= key <= pygame.K_KP9:
            j = (key - pygame.K_1) if key <= pygame.K_9 else (key - pygame.K_KP1)
            if t != "continuum" and j < len(self.items[k].boxes):
                self._choose(k, j, now)

    # --- drawing -------------------------------------------------------------------------------------------
    def draw(self, surf: pygame.Surface, r: Renderer) -> None:
        """Draw the page. The continuum marker appears only after the participant placed it."""
        c = r.c
        surf.fill(c.background)
        w, h = surf.get_size()
        r.blit_text(surf, self.inst.participant_title, (w // 2, int(h * 0.10)), r.font_big)
        y = int(h * 0.17)
        for line in wrap(r.font, self.inst.instructions, int(w * 0.8)):
            r.blit_text(surf, line, (w // 2, y), r.font, anchor="midtop")
            y += r.font.get_linesize()
        for k, it in enumerate(self.items):
            missing = self.refused > 0 and it.shown_value is None
            if k == self.focus or missing:
                pygame.draw.rect(surf, c.highlight if missing else c.muted, it.row, 1, border_radius=6)
            sel = self._shown_index(k)
            if self.inst.type == "semantic_differential":
                r.blit_text(surf, it.left, (it.boxes[0].left - 24, it.row.centery), r.font, anchor="midright")
                r.blit_text(surf, it.right, (it.boxes[-1].right + 24, it.row.centery), r.font, anchor="midleft")
                for j, b in enumerate(it.boxes):
                    if j == sel:
                        pygame.draw.rect(surf, c.highlight, b)
                    pygame.draw.rect(surf, c.text, b, 2)
                    r.blit_text(surf, str(j + 1), (b.centerx, b.bottom + 14), r.font_small, c.muted)
            elif self.inst.type == "continuum":
                x0, x1, ly = it.line
                pygame.draw.line(surf, c.text, (x0, ly), (x1, ly), 3)
                for x in (x0, x1):
                    pygame.draw.line(surf, c.text, (x, ly - 14), (x, ly + 14), 3)
                r.blit_text(surf, it.left, (x0, ly + 24), r.font_small, anchor="midtop")
                r.blit_text(surf, it.right, (x1, ly + 24), r.font_small, anchor="midtop")
                if it.shown_value is not None:
                    x, _ = self.line_point(it.item_id, it.shown_value)
                    pygame.draw.polygon(surf, c.highlight, [(x, ly - 2), (x - 10, ly - 24), (x + 10, ly - 24)])
                    pygame.draw.line(surf, c.highlight, (x, ly - 16), (x, ly + 16), 3)
            else:
                for j, (b, o) in enumerate(zip(it.boxes, self.inst.options, strict=True)):
                    pygame.draw.rect(surf, c.highlight if j == sel else c.disabled, b, border_radius=6)
                    col = c.background if j == sel else c.text
                    r.blit_text(surf, f"{j + 1}  {o.label}", (b.left + 18, b.centery), r.font, col, anchor="midleft")
        ok = self.complete()
        pygame.draw.rect(surf, c.button if ok else c.disabled, self.button, border_radius=8)
        if self.focus == len(self.items):
            pygame.draw.rect(surf, c.text, self.button.inflate(8, 8), 2, border_radius=10)
        r.blit_text(surf, "Continue", self.button.center, r.font, c.text if ok else c.muted)
        if self.refused and not ok:
            r.blit_text(surf, "Please answer every item.", (w // 2, self.button.top - 22), r.font_small, c.highlight)
        elif self.skip_asked and not self.done:
            empty = sum(1 for k in range(len(self.items)) if not self.answered(k))
            if empty:
                msg = f"{empty} item(s) left empty: press Continue again to skip, or answer them now."
                r.blit_text(surf, msg, (w // 2, self.button.top - 22), r.font_small, c.highlight)
        r.blit_text(surf, KEY_HELP[self.inst.type], (w // 2, h - 14), r.font_small, c.muted, anchor="midbottom")

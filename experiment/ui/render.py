"""Pure drawing of the participant's screens onto a pygame Surface, from a state dict and a DisplayConfig.

Nothing here opens a window or reads shared memory, so every screen renders headless (SDL dummy driver) and
tests can check its pixels. Screens:

* ``game`` (Experiment 2, paper Fig. 10): red target circles on a circle, the blue centre circle, the current
  target highlighted, finished targets dimmed (hit / miss colours), a short hit/miss message, the progress
  ("target 3 of 8") and the cursor at the handle position. Nothing about the robot (no force, no reference, no
  MPC target) is drawn: the participant must not learn the robot's intention.
* ``exp1`` (Experiment 1): the centre marker and the cursor.
* ``text`` (instructions, pause): a title and wrapped paragraphs from the protocol.
* ``questionnaire``: drawn by :class:`experiment.ui.questionnaire.Form` with this module's fonts and colours.
* a pilot marker (orange border and "PILOT" label, as PsychoPy marks pilot runs) on every screen when
  ``config.pilot``.

Geometry: the handle position (m) maps to pixels about the window centre, ``x_px = cx + x * pixels_per_m``,
``y_px = cy - y * pixels_per_m`` (screen y grows downward, handle +y is up on screen). Target k of n sits at
angle ``2*pi*k/n`` from +x, counter-clockwise, at ``radius_m`` from the centre.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING, Any, Literal

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402
from pydantic import BaseModel, ConfigDict, Field, ValidationError  # noqa: E402

from experiment.errors import UserError  # noqa: E402

if TYPE_CHECKING:
    from experiment.ui.questionnaire import Form

Colour = tuple[int, int, int]


class Colours(BaseModel):
    """RGB colours (0..255) of the screens."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    background: Colour = (20, 20, 20)
    target: Colour = (210, 30, 30)  # red targets (Fig. 10)
    centre: Colour = (40, 90, 230)  # blue centre circle (Fig. 10)
    cursor: Colour = (255, 255, 255)
    highlight: Colour = (255, 215, 0)  # current target
    hit: Colour = (40, 170, 70)
    miss: Colour = (110, 110, 110)
    text: Colour = (235, 235, 235)
    muted: Colour = (150, 150, 150)
    pilot: Colour = (255, 140, 0)  # PsychoPy's pilot-mode orange
    button: Colour = (60, 120, 200)
    disabled: Colour = (70, 70, 70)


class DisplayConfig(BaseModel):
    """The participant display's settings (carried by the protocol). Lengths in m unless the name says px."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    width_px: int = Field(1280, ge=320, le=16384)
    height_px: int = Field(800, ge=240, le=16384)
    fullscreen: bool = False  # scaled to the whole screen at any resolution (aspect kept, letterboxed)
    screen: int | Literal["last"] = 0  # display index for multi-monitor setups; "last" = the highest-numbered
    video_driver: str | None = None  # SDL_VIDEODRIVER to force ("dummy" headless, "x11"); None = SDL's choice
    fps: float = Field(60.0, gt=0, le=500)
    colours: Colours = Colours()
    pixels_per_m: float = Field(3000.0, gt=0)  # handle metres -> screen pixels
    pilot: bool = False
    # Experiment 2 geometry (must match the task's targets)
    n_targets: int = Field(8, ge=1, le=64)
    radius_m: float = Field(0.1, gt=0)
    target_radius_m: float = Field(0.012, gt=0)
    centre_radius_m: float = Field(0.012, gt=0)
    cursor_radius_px: int = Field(7, ge=1)
    feedback_s: float = Field(0.6, ge=0)  # how long "Hit"/"Miss" stays after a target finishes
    font_px: int = Field(34, ge=8)
    continuum_px: int = Field(640, ge=100)  # length of the comfort line on screen

    @property
    def size(self) -> tuple[int, int]:
        return (self.width_px, self.height_px)


def load_display_config(data: dict[str, Any] | DisplayConfig | None, where: str = "display") -> DisplayConfig:
    """Validate a display config dict; errors raise UserError naming ``where`` and the field path."""
    if isinstance(data, DisplayConfig):
        return data
    try:
        return DisplayConfig.model_validate(data or {})
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(p) for p in err["loc"]) or "(top level)"
        raise UserError(f"{where}: {field}: {err['msg']}") from exc


def _rgb(value: Any) -> Colour:
    """``"#rrggbb"`` or an (r, g, b) sequence -> (r, g, b)."""
    if isinstance(value, str):
        h = value.lstrip("#")
        return (int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16))
    r, g, b = value
    return (int(r), int(g), int(b))


_PROTOCOL_COLOURS = {
    "background": "background", "text": "text", "cursor": "cursor", "start": "centre", "target": "target",
    "active_target": "highlight", "hit": "hit", "missed": "miss",
}  # fmt: skip


def from_protocol(display: Any, targets: Any = None, pilot: bool = False, **overrides: Any) -> DisplayConfig:
    """DisplayConfig from the protocol's ``display`` block (``experiment.protocol.schema.Display``: mode, screen,
    resolution, pixels_per_m, fps, colours as "#rrggbb") and its Exp 2 ``targets`` block (n_targets, radius_m,
    target_radius_m, centre_radius_m); ``overrides`` win (e.g. ``video_driver="dummy"``)."""
    data: dict[str, Any] = {
        "fullscreen": getattr(display, "mode", "window") == "fullscreen",
        "screen": getattr(display, "screen", 0),
        "pixels_per_m": float(getattr(display, "pixels_per_m", DisplayConfig().pixels_per_m)),
        "fps": float(getattr(display, "fps", 60)),
        "pilot": bool(pilot),
    }
    res = getattr(display, "resolution", None)
    if res is not None:
        data["width_px"], data["height_px"] = int(res[0]), int(res[1])
    cols = getattr(display, "colours", None)
    if cols is not None:
        mine = Colours().model_dump()
        for theirs, ours in _PROTOCOL_COLOURS.items():
            if hasattr(cols, theirs):
                mine[ours] = _rgb(getattr(cols, theirs))
        data["colours"] = mine
    if targets is not None:
        for name in ("n_targets", "radius_m", "target_radius_m", "centre_radius_m"):
            data[name] = getattr(targets, name)
    data.update(overrides)
    return load_display_config(data, "protocol display")


def to_px(cfg: DisplayConfig, size: tuple[int, int], x_m: float, y_m: float) -> tuple[int, int]:
    """Handle position (m) -> pixel (x right, y down) about the surface centre."""
    cx, cy = size[0] / 2.0, size[1] / 2.0
    return (round(cx + x_m * cfg.pixels_per_m), round(cy - y_m * cfg.pixels_per_m))


def target_positions_m(cfg: DisplayConfig) -> list[tuple[float, float]]:
    """Target centres (m): k at angle 2*pi*k/n from +x, counter-clockwise."""
    n = cfg.n_targets
    return [
        (cfg.radius_m * math.cos(2 * math.pi * k / n), cfg.radius_m * math.sin(2 * math.pi * k / n)) for k in range(n)
    ]


def target_positions_px(cfg: DisplayConfig, size: tuple[int, int]) -> list[tuple[int, int]]:
    """Target centres in pixels."""
    return [to_px(cfg, size, x, y) for x, y in target_positions_m(cfg)]


def wrap(font: pygame.font.Font, text: str, width_px: int) -> list[str]:
    """Greedy word wrap of ``text`` (paragraphs split on newlines) to lines no wider than ``width_px``."""
    lines: list[str] = []
    for para in text.split("\n"):
        words = para.split()
        if not words:
            lines.append("")
            continue
        line = words[0]
        for w in words[1:]:
            if font.size(line + " " + w)[0] <= width_px:
                line += " " + w
            else:
                lines.append(line)
                line = w
        lines.append(line)
    return lines


class Renderer:
    """Draws each screen; holds the fonts (pygame.font must be initialised; the constructor does it)."""

    def __init__(self, cfg: DisplayConfig) -> None:
        if not pygame.font.get_init():
            pygame.font.init()
        self.cfg = cfg
        self.font = pygame.font.Font(None, cfg.font_px)
        self.font_small = pygame.font.Font(None, max(8, int(cfg.font_px * 0.75)))
        self.font_big = pygame.font.Font(None, int(cfg.font_px * 1.5))

    @property
    def c(self) -> Colours:
        return self.cfg.colours

    def with_geometry(self, **geometry: Any) -> Renderer:
        """A renderer with some config fields replaced (e.g. a condition's target geometry)."""
        data = self.cfg.model_dump()
        data.update(geometry)
        return Renderer(load_display_config(data, "display geometry"))

    # --- helpers -----------------------------------------------------------------------------------------
    def blit_text(
        self,
        surf: pygame.Surface,
        text: str,
        pos: tuple[int, int],
        font: pygame.font.Font | None = None,
        colour: Colour | None = None,
        anchor: str = "center",
    ) -> pygame.Rect:
        """Draw one line of text anchored at ``pos`` (anchor is a pygame.Rect attribute name)."""
        img = (font or self.font).render(text, True, colour or self.c.text)
        rect = img.get_rect(**{anchor: pos})
        surf.blit(img, rect)
        return rect

    def pilot_marker(self, surf: pygame.Surface) -> None:
        """Orange border and a "PILOT" label (top left), drawn last so nothing covers it."""
        w, h = surf.get_size()
        b = max(6, min(w, h) // 80)
        pygame.draw.rect(surf, self.c.pilot, pygame.Rect(0, 0, w, h), b)
        label = self.font_small.render("PILOT", True, self.c.background)
        box = label.get_rect(topleft=(b, b)).inflate(16, 8)
        box.topleft = (b, b)
        pygame.draw.rect(surf, self.c.pilot, box)
        surf.blit(label, label.get_rect(center=box.center))

    def cursor(self, surf: pygame.Surface, state: dict[str, float]) -> tuple[int, int]:
        """The handle cursor, clamped to the surface; returns its pixel centre."""
        w, h = surf.get_size()
        x, y = to_px(self.cfg, (w, h), float(state.get("px", 0.0)), float(state.get("py", 0.0)))
        x, y = min(max(x, 0), w - 1), min(max(y, 0), h - 1)
        r = self.cfg.cursor_radius_px
        pygame.draw.circle(surf, self.c.cursor, (x, y), r)
        return (x, y)

    def _radius_px(self, r_m: float) -> int:
        return max(2, round(r_m * self.cfg.pixels_per_m))

    def _status_line(self, surf: pygame.Surface, state: dict[str, float]) -> bool:
        """Neutral message when the device is stopped; True when drawn."""
        if state.get("estop", 0.0) >= 0.5:
            w, h = surf.get_size()
            self.blit_text(surf, "Stopped - please wait for the experimenter", (w // 2, h - 40), self.font)
            return True
        return False

    # --- screens -----------------------------------------------------------------------------------------
    def game(
        self,
        surf: pygame.Surface,
        state: dict[str, float],
        outcomes: dict[int, int] | None = None,
        caption: str = "",
    ) -> None:
        """Experiment 2 (Fig. 10). ``outcomes``: finished target index -> 1 hit / 2 miss (kept by the display)."""
        cfg, c = self.cfg, self.c
        surf.fill(c.background)
        size = surf.get_size()
        outcomes = outcomes or {}
        current = int(state.get("target", -1))
        rt = self._radius_px(cfg.target_radius_m)
        pygame.draw.circle(surf, c.centre, to_px(cfg, size, 0.0, 0.0), self._radius_px(cfg.centre_radius_m))
        for k, p in enumerate(target_positions_px(cfg, size)):
            if k == current:
                pygame.draw.circle(surf, c.highlight, p, rt)
                pygame.draw.circle(surf, c.text, p, rt + 4, 2)
            elif outcomes.get(k) == 1:
                pygame.draw.circle(surf, c.hit, p, rt)
            elif outcomes.get(k) == 2:
                pygame.draw.circle(surf, c.miss, p, rt)
            else:
                pygame.draw.circle(surf, c.target, p, rt)
        n = int(state.get("n_targets", 0)) or cfg.n_targets
        done = int(state.get("targets_done", 0))
        w, h = size
        progress = f"target {min(done + 1, n)} of {n}" if done < n else f"all {n} targets done"
        self.blit_text(surf, progress, (w - 24, 20), self.font, c.muted, anchor="topright")
        fb = int(state.get("feedback", 0))
        age = float(state.get("t", 0.0)) - float(state.get("feedback_t", 0.0))
        if fb in (1, 2) and 0.0 <= age <= cfg.feedback_s:
            self.blit_text(
                surf, "Hit" if fb == 1 else "Miss", (w // 2, 40), self.font_big, c.hit if fb == 1 else c.miss
            )
        if caption:
            self.blit_text(surf, caption, (w // 2, h - 40), self.font_small, c.muted)
        self._status_line(surf, state)
        self.cursor(surf, state)
        if cfg.pilot:
            self.pilot_marker(surf)

    def exp1(self, surf: pygame.Surface, state: dict[str, float], caption: str = "") -> None:
        """Experiment 1: the centre marker and the cursor (the participant holds the handle in the centre)."""
        cfg, c = self.cfg, self.c
        surf.fill(c.background)
        w, h = surf.get_size()
        centre = to_px(cfg, (w, h), 0.0, 0.0)
        r = self._radius_px(cfg.centre_radius_m)
        pygame.draw.line(surf, c.muted, (centre[0] - 3 * r, centre[1]), (centre[0] + 3 * r, centre[1]), 1)
        pygame.draw.line(surf, c.muted, (centre[0], centre[1] - 3 * r), (centre[0], centre[1] + 3 * r), 1)
        pygame.draw.circle(surf, c.centre, centre, r)
        if caption:
            self.blit_text(surf, caption, (w // 2, h - 40), self.font_small, c.muted)
        self._status_line(surf, state)
        self.cursor(surf, state)
        if cfg.pilot:
            self.pilot_marker(surf)

    def text(self, surf: pygame.Surface, title: str, body: str, footer: str = "") -> None:
        """Instructions or pause: a title, wrapped body text and an optional footer."""
        c = self.c
        surf.fill(c.background)
        w, h = surf.get_size()
        y = h // 6
        if title:
            y = self.blit_text(surf, title, (w // 2, y), self.font_big).bottom + 30
        lh = self.font.get_linesize()
        for line in wrap(self.font, body, int(w * 0.75)):
            if line:
                self.blit_text(surf, line, (w // 2, y), self.font, anchor="midtop")
            y += lh
        if footer:
            self.blit_text(surf, footer, (w // 2, h - 50), self.font_small, c.muted)
        if self.cfg.pilot:
            self.pilot_marker(surf)

    def questionnaire(self, surf: pygame.Surface, form: Form) -> None:
        """A questionnaire page (the form draws its widgets with this renderer)."""
        form.draw(surf, self)
        if self.cfg.pilot:
            self.pilot_marker(surf)

    def blank(self, surf: pygame.Surface) -> None:
        surf.fill(self.c.background)
        if self.cfg.pilot:
            self.pilot_marker(surf)


# what the protocol process shows (experiment.protocol.runner); experiment.protocol.screens draws the same texts
WELCOME_TITLE = "Welcome"  # neutral: the protocol's title names the study's aim, which participants must not read
READY_FOOTER = "The experimenter will start when you are ready."
PAUSE = {"title": "Break", "text": "Please let go of the handle and rest.", "footer": "The experimenter will continue."}
STOP_MESSAGE = "The session has stopped. Please let go of the handle and wait for the experimenter."
END_MESSAGE = "Thank you, this part is over. Please let go of the handle and wait for the experimenter."


def block_title(index: int, n: int) -> str:
    return f"Block {index} of {n}"


EXAMPLE_STATE: dict[str, float] = {
    "t": 12.3, "px": 0.035, "py": 0.052, "target": 2.0, "targets_done": 2.0, "n_targets": 8.0,
    "feedback": 1.0, "feedback_t": 12.0, "running": 1.0,
}  # fmt: skip

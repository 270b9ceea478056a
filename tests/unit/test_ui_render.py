"""Headless rendering of every participant screen, checked pixel by pixel (SDL dummy driver)."""

from __future__ import annotations

import math
import os

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame  # noqa: E402
import pytest  # noqa: E402

from experiment.errors import UserError  # noqa: E402
from experiment.protocol.instruments import load_instrument  # noqa: E402
from experiment.protocol.screens import render_examples  # noqa: E402
from experiment.ui.answers import plan  # noqa: E402
from experiment.ui.questionnaire import Form  # noqa: E402
from experiment.ui.render import (  # noqa: E402
    DisplayConfig,
    Renderer,
    load_display_config,
    target_positions_px,
    to_px,
)

CFG = DisplayConfig()


def px(surf: pygame.Surface, p: tuple[int, int]) -> tuple[int, int, int]:
    return tuple(surf.get_at(p))[:3]


def state(**kw: float) -> dict[str, float]:
    base = {"t": 5.0, "px": 0.0, "py": 0.0, "target": -1.0, "targets_done": 0.0, "n_targets": 8.0}
    base.update(kw)
    return base


@pytest.mark.parametrize(("n", "radius_m", "ppm"), [(8, 0.1, 3000.0), (5, 0.08, 2500.0), (12, 0.12, 2000.0)])
def test_targets_sit_on_the_circle_counter_clockwise_from_plus_x(n: int, radius_m: float, ppm: float) -> None:
    cfg = CFG.model_copy(update={"n_targets": n, "radius_m": radius_m, "pixels_per_m": ppm})
    surf = pygame.Surface(cfg.size)
    Renderer(cfg).game(surf, state(), {})
    cx, cy = cfg.width_px / 2, cfg.height_px / 2
    r_px = radius_m * ppm
    for k in range(n):
        a = 2 * math.pi * k / n
        expect = (round(cx + r_px * math.cos(a)), round(cy - r_px * math.sin(a)))  # +y is up on screen
        assert target_positions_px(cfg, cfg.size)[k] == expect
        assert px(surf, expect) == cfg.colours.target, f"target {k} of {n} not red at {expect}"
        # half-way between two neighbouring targets on the circle there is only background
        b = a + math.pi / n
        mid = (round(cx + r_px * math.cos(b)), round(cy - r_px * math.sin(b)))
        assert px(surf, mid) == cfg.colours.background
    off = round(0.7 * cfg.centre_radius_m * ppm)  # inside the blue start circle, beside the cursor
    assert px(surf, (round(cx) + off, round(cy))) == cfg.colours.centre
    assert px(surf, (round(cx), round(cy))) == cfg.colours.cursor  # handle at (0, 0)
    # target 0 is to the right of the centre, and for n = 8 target 2 straight above it
    assert target_positions_px(cfg, cfg.size)[0][0] > cx
    if n == 8:
        assert target_positions_px(cfg, cfg.size)[2] == (round(cx), round(cy - r_px))


def test_cursor_is_drawn_at_the_handle_position() -> None:
    surf = pygame.Surface(CFG.size)
    Renderer(CFG).game(surf, state(px=0.04, py=-0.03), {})
    at = to_px(CFG, CFG.size, 0.04, -0.03)
    assert at == (640 + 120, 400 + 90)  # 3000 px/m; -y is down on screen
    assert px(surf, at) == CFG.colours.cursor
    assert px(surf, (760, 400 - 90)) == CFG.colours.background  # not mirrored
    assert px(surf, (at[0] + CFG.cursor_radius_px + 2, at[1])) == CFG.colours.background  # a small cursor
    # far outside the window: clamped to the edge, still visible
    Renderer(CFG).game(surf, state(px=1.0, py=0.0), {})
    assert px(surf, (CFG.width_px - 1, 400)) == CFG.colours.cursor


def test_current_target_highlighted_and_finished_targets_show_hit_or_miss() -> None:
    surf = pygame.Surface(CFG.size)
    Renderer(CFG).game(surf, state(target=3.0, targets_done=2.0), {1: 1, 2: 2})
    pos = target_positions_px(CFG, CFG.size)
    assert px(surf, pos[3]) == CFG.colours.highlight
    assert px(surf, pos[1]) == CFG.colours.hit
    assert px(surf, pos[2]) == CFG.colours.miss
    for k in (0, 4, 5, 6, 7):
        assert px(surf, pos[k]) == CFG.colours.target


def count_colour(surf: pygame.Surface, colour: tuple[int, int, int], rect: pygame.Rect) -> int:
    return sum(px(surf, (x, y)) == colour for x in range(rect.left, rect.right) for y in range(rect.top, rect.bottom))


def test_hit_feedback_shows_for_feedback_s_only() -> None:
    surf = pygame.Surface(CFG.size)
    top = pygame.Rect(540, 10, 200, 60)
    Renderer(CFG).game(surf, state(t=10.2, feedback=1.0, feedback_t=10.0), {})
    assert count_colour(surf, CFG.colours.hit, top) > 50
    Renderer(CFG).game(surf, state(t=10.2, feedback=2.0, feedback_t=10.0), {})
    assert count_colour(surf, CFG.colours.hit, top) == 0 and count_colour(surf, CFG.colours.miss, top) > 50
    Renderer(CFG).game(surf, state(t=10.0 + CFG.feedback_s + 0.1, feedback=1.0, feedback_t=10.0), {})
    assert count_colour(surf, CFG.colours.hit, top) == 0


def test_progress_text_changes_with_targets_done() -> None:
    a, b = pygame.Surface(CFG.size), pygame.Surface(CFG.size)
    region = pygame.Rect(CFG.width_px - 300, 0, 300, 60)
    Renderer(CFG).game(a, state(targets_done=2.0), {})
    Renderer(CFG).game(b, state(targets_done=3.0), {})
    assert count_colour(a, CFG.colours.muted, region) > 20  # "target 3 of 8" is drawn
    assert pygame.image.tobytes(a.subsurface(region), "RGB") != pygame.image.tobytes(b.subsurface(region), "RGB")


def test_nothing_about_the_robot_is_drawn() -> None:
    """Forces, commands and velocities must not change the picture: it would reveal the robot's intention."""
    a, b = pygame.Surface(CFG.size), pygame.Surface(CFG.size)
    s = state(px=0.02, py=0.01, target=1.0)
    Renderer(CFG).game(a, s, {})
    Renderer(CFG).game(b, {**s, "ux": 25.0, "uy": -25.0, "fx": 12.0, "fy": 3.0, "vx": 0.5, "vy": -0.4}, {})
    assert pygame.image.tobytes(a, "RGB") == pygame.image.tobytes(b, "RGB")


def test_exp1_centre_marker_and_cursor() -> None:
    surf = pygame.Surface(CFG.size)
    Renderer(CFG).exp1(surf, {"px": 0.0, "py": 0.0})
    assert px(surf, (640, 400)) == CFG.colours.cursor  # cursor over the centre
    assert px(surf, (640 + 20, 400)) == CFG.colours.centre  # 12 mm centre marker = 36 px radius
    Renderer(CFG).exp1(surf, {"px": -0.05, "py": 0.02})
    assert px(surf, (640, 400)) == CFG.colours.centre
    assert px(surf, (640 - 150, 400 - 60)) == CFG.colours.cursor
    assert count_colour(surf, CFG.colours.target, pygame.Rect(0, 0, CFG.width_px, CFG.height_px)) == 0  # no targets


def screens(cfg: DisplayConfig) -> dict[str, pygame.Surface]:
    r = Renderer(cfg)
    out = {}
    for name in ("game", "exp1", "text", "blank", "godspeed_v", "comfort_continuum", "exp1_force_rating"):
        s = pygame.Surface(cfg.size)
        if name == "game":
            r.game(s, state(target=0.0), {})
        elif name == "exp1":
            r.exp1(s, state())
        elif name == "text":
            r.text(s, "Pause", "Please rest.", "The experimenter will continue.")
        elif name == "blank":
            r.blank(s)
        else:
            inst = load_instrument(name)
            r.questionnaire(s, Form(inst, plan(inst, 1), cfg.size, 0.0))
        out[name] = s
    return out


def test_pilot_marker_on_every_screen_and_only_in_pilot() -> None:
    orange = CFG.colours.pilot
    w, h = CFG.size
    edge = [(0, 0), (w - 1, h - 1), (w // 2, 2), (2, h // 2), (w - 3, h // 3), (w // 3, h - 3)]
    for name, s in screens(CFG.model_copy(update={"pilot": True})).items():
        assert all(px(s, p) == orange for p in edge), f"{name}: pilot border missing"
        assert count_colour(s, CFG.colours.background, pygame.Rect(10, 10, 90, 30)) > 20, f"{name}: no PILOT label"
    for name, s in screens(CFG).items():
        assert count_colour(s, orange, pygame.Rect(0, 0, w, 12)) == 0, f"{name}: pilot marker in a real session"


def test_continuum_has_no_marker_until_placed() -> None:
    inst = load_instrument("comfort_continuum")
    form = Form(inst, plan(inst), CFG.size, 0.0)
    surf = pygame.Surface(CFG.size)
    r = Renderer(CFG)
    r.questionnaire(surf, form)
    x0, x1, y = form.items[0].line
    band = pygame.Rect(x0 - 15, y - 30, x1 - x0 + 30, 60)
    assert count_colour(surf, CFG.colours.highlight, band) == 0  # no preset marker anywhere on the line
    assert px(surf, ((x0 + x1) // 2, y)) == CFG.colours.text  # the line itself is there
    assert form.items[0].shown_value is None and not form.complete()
    form.handle(pygame.event.Event(pygame.MOUSEBUTTONDOWN, pos=(x0 + (x1 - x0) * 3 // 4, y), button=1), 1.0)
    r.questionnaire(surf, form)
    assert count_colour(surf, CFG.colours.highlight, band) > 30
    xm = x0 + (x1 - x0) * 3 // 4
    assert count_colour(surf, CFG.colours.highlight, pygame.Rect(xm - 12, y - 30, 25, 60)) == count_colour(
        surf, CFG.colours.highlight, band
    )  # the marker is where the participant clicked, nowhere else


def test_render_examples_writes_every_screen(tmp_path) -> None:
    paths = render_examples(tmp_path)
    assert {p.stem for p in paths} >= {"game", "game_pilot", "exp1", "instructions", "pause", "godspeed_v"}
    for p in paths:
        img = pygame.image.load(str(p))
        assert img.get_size() == CFG.size


def test_bad_display_config_is_a_user_error() -> None:
    with pytest.raises(UserError, match=r"^protocols/x.yaml: display: colours.target"):
        load_display_config({"colours": {"target": "red"}}, "protocols/x.yaml: display")
    with pytest.raises(UserError, match="pixels_per_m"):
        load_display_config({"pixels_per_m": -1})


def test_display_config_from_the_protocol_schema() -> None:
    from experiment.protocol.schema import Display, TargetSettings
    from experiment.ui.render import from_protocol

    disp = Display(mode="fullscreen", screen=1, resolution=(1920, 1080), pixels_per_m=2500.0)
    tgt = TargetSettings(n_targets=6, radius_m=0.06, target_radius_m=0.0075, centre_radius_m=0.006)
    cfg = from_protocol(disp, tgt, pilot=True, video_driver="dummy")
    assert cfg.fullscreen and cfg.screen == 1 and cfg.size == (1920, 1080) and cfg.pilot
    assert (cfg.n_targets, cfg.radius_m, cfg.pixels_per_m) == (6, 0.06, 2500.0)
    assert cfg.colours.target == (0xD6, 0x27, 0x28) and cfg.colours.centre == (0x1F, 0x77, 0xB4)
    surf = pygame.Surface(cfg.size)
    Renderer(cfg).game(surf, state(target=1.0), {})
    pos = target_positions_px(cfg, cfg.size)
    assert pos[0] == (960 + 150, 540) and px(surf, pos[0]) == cfg.colours.target
    assert px(surf, pos[1]) == cfg.colours.highlight

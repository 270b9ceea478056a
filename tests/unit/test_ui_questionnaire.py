"""Questionnaires driven by scripted mouse/keyboard events through pygame's event queue; terminal fallback."""

from __future__ import annotations

import io
import os
import queue

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame  # noqa: E402
import pytest  # noqa: E402

from experiment.errors import UserError  # noqa: E402
from experiment.protocol.instruments import load_instrument  # noqa: E402
from experiment.ui.answers import Answer, Presentation, plan  # noqa: E402
from experiment.ui.display import Display  # noqa: E402
from experiment.ui.questionnaire import Form  # noqa: E402
from experiment.ui.render import DisplayConfig, Renderer  # noqa: E402
from experiment.ui.terminal import ask_terminal  # noqa: E402

SIZE = (1280, 800)
GODSPEED = load_instrument("godspeed_v")
COMFORT = load_instrument("comfort_continuum")
FORCE = load_instrument("exp1_force_rating")


@pytest.fixture(scope="module", autouse=True)
def window():
    pygame.display.init()
    pygame.display.set_mode(SIZE)
    yield
    pygame.display.quit()


def click(pos: tuple[int, int]) -> None:
    pygame.event.post(pygame.event.Event(pygame.MOUSEBUTTONDOWN, pos=pos, button=1))
    pygame.event.post(pygame.event.Event(pygame.MOUSEBUTTONUP, pos=pos, button=1))


def key(k: int, mod: int = 0) -> None:
    pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=k, mod=mod, unicode=""))


def pump(form: Form, now: float) -> None:
    """Hand every queued event to the form as handled at ``now`` (s)."""
    for ev in pygame.event.get():
        form.handle(ev, now)


def test_plan_draws_item_order_from_seed_and_validates_given_orders() -> None:
    a, b = plan(GODSPEED, 3), plan(GODSPEED, 3)
    assert a == b and sorted(a.order) == sorted(i.id for i in GODSPEED.items)
    orders = {tuple(plan(GODSPEED, s).order) for s in range(40)}
    assert len(orders) == 6  # item_order: true -> every permutation of the 3 items occurs
    assert not any(any(plan(GODSPEED, s).flipped.values()) for s in range(40))  # pole_side: false in the file
    assert plan(COMFORT, 1).order == ["comfort"]
    with pytest.raises(UserError, match=r"^questionnaires/godspeed_v.yaml: presentation order"):
        plan(GODSPEED, order=["anxious_relaxed", "anxious_relaxed", "agitated_calm"])
    with pytest.raises(UserError, match="unknown items"):
        plan(GODSPEED, flipped={"nope": True})
    with pytest.raises(UserError, match="categorical"):
        plan(FORCE, flipped={"force": True})


def test_semantic_differential_by_mouse_with_flipped_poles_and_response_times() -> None:
    pres = Presentation(
        order=["quiescent_surprised", "anxious_relaxed", "agitated_calm"],
        flipped={"anxious_relaxed": True, "agitated_calm": False, "quiescent_surprised": False},
    )
    form = Form(GODSPEED, pres, SIZE, onset=100.0)
    assert form.items[1].left == "Relaxed"  # flipped: shown left is the file's right pole
    click(form.box_center("quiescent_surprised", 3))  # shown 4
    pump(form, 101.5)
    click(form.box_center("anxious_relaxed", 0))  # leftmost box = "Relaxed" = value 5 on the item's orientation
    pump(form, 103.0)
    click(form.box_center("agitated_calm", 1))
    pump(form, 104.0)
    click(form.box_center("agitated_calm", 2))  # changed the mind
    pump(form, 105.25)
    assert not form.done
    click(form.button.center)
    pump(form, 106.0)
    assert form.done and form.submitted_at == 106.0
    ans = {a.item: a for a in form.answers()}
    assert [a.item for a in form.answers()] == ["anxious_relaxed", "agitated_calm", "quiescent_surprised"]
    assert ans["anxious_relaxed"].value == 5.0 and ans["anxious_relaxed"].shown["flipped"] is True
    assert ans["quiescent_surprised"].value == 4.0 and ans["quiescent_surprised"].shown["position"] == 0
    assert ans["agitated_calm"].value == 3.0
    assert ans["quiescent_surprised"].rt_s == pytest.approx(1.5)
    assert ans["anxious_relaxed"].rt_s == pytest.approx(3.0)
    assert ans["agitated_calm"].rt_s == pytest.approx(5.25)  # the last change counts
    assert ans["agitated_calm"].history == [(4.0, 2.0), (5.25, 3.0)]
    assert ans["anxious_relaxed"].shown["order"] == pres.order
    assert all(GODSPEED.valid(a.value) for a in ans.values())


def test_godspeed_not_required_may_skip_an_item_after_one_confirmation() -> None:
    form = Form(GODSPEED, plan(GODSPEED), SIZE, onset=0.0)
    click(form.box_center("anxious_relaxed", 4))
    click(form.button.center)
    pump(form, 2.0)
    assert not form.done and form.skip_asked  # one click on Continue with empty items only asks
    surf = pygame.Surface(SIZE)
    form.draw(surf, Renderer(DisplayConfig()))
    click(form.button.center)  # the second confirms
    pump(form, 3.0)
    ans = {a.item: a for a in form.answers()}
    assert form.done and form.skip_confirmed and ans["anxious_relaxed"].value == 5.0
    assert ans["agitated_calm"].value is None and ans["agitated_calm"].rt_s is None


def test_complete_page_submits_at_once_and_title_is_neutral() -> None:
    form = Form(GODSPEED, plan(GODSPEED), SIZE, onset=0.0)
    for item in ("anxious_relaxed", "agitated_calm", "quiescent_surprised"):
        click(form.box_center(item, 2))
    click(form.button.center)
    pump(form, 1.0)
    assert form.done and not form.skip_asked and not form.skip_confirmed
    assert GODSPEED.participant_title == "Questions" and GODSPEED.title == "Perceived safety"


def test_semantic_differential_by_keyboard() -> None:
    form = Form(GODSPEED, Presentation(["anxious_relaxed", "agitated_calm", "quiescent_surprised"], {}), SIZE, 0.0)
    key(pygame.K_RIGHT)  # nothing chosen yet: starts at the middle (3)
    key(pygame.K_RIGHT)  # 4
    pump(form, 1.0)
    key(pygame.K_DOWN)
    key(pygame.K_2)  # digit = shown box; the focus stays on the item
    key(pygame.K_3)  # so a second digit corrects it
    pump(form, 2.0)
    key(pygame.K_TAB)  # Tab moves on (the page's footer says so)
    key(pygame.K_KP5)
    pump(form, 3.0)
    key(pygame.K_RETURN)
    pump(form, 4.0)
    assert form.done
    assert [a.value for a in form.answers()] == [4.0, 3.0, 5.0]
    assert [a.rt_s for a in form.answers()] == [1.0, 2.0, 3.0]


def test_continuum_required_refuses_empty_submit_then_records_drag_history() -> None:
    pres = Presentation(["comfort"], {"comfort": True})  # shown left = "very comfortable"
    form = Form(COMFORT, pres, SIZE, onset=10.0)
    key(pygame.K_RETURN)
    click(form.button.center)
    pump(form, 11.0)
    assert not form.done and form.refused == 2  # the line's start is not an answer
    pygame.event.post(pygame.event.Event(pygame.MOUSEBUTTONDOWN, pos=form.line_point("comfort", -50.0), button=1))
    pump(form, 12.0)
    for k, v in enumerate((-40.0, -20.0, 10.0)):
        pygame.event.post(pygame.event.Event(pygame.MOUSEMOTION, pos=form.line_point("comfort", v), rel=(1, 0),
                                             buttons=(1, 0, 0)))  # fmt: skip
        pump(form, 12.5 + k * 0.5)
    pygame.event.post(pygame.event.Event(pygame.MOUSEBUTTONUP, pos=form.line_point("comfort", 10.0), button=1))
    pygame.event.post(pygame.event.Event(pygame.MOUSEMOTION, pos=(5, 5), rel=(1, 0), buttons=(0, 0, 0)))
    pump(form, 14.0)  # motion after release does not move the marker
    key(pygame.K_RETURN)
    pump(form, 15.0)
    assert form.done
    (a,) = form.answers()
    # shown 10 on a flipped line = -10 on the item's own orientation (-100 = "very uncomfortable")
    assert a.value == pytest.approx(-10.0, abs=0.4)
    assert a.rt_s == pytest.approx(3.5)
    assert [t for t, _ in a.history] == [2.0, 2.5, 3.0, 3.5]
    assert [v for _, v in a.history] == pytest.approx([50.0, 40.0, 20.0, -10.0], abs=0.4)
    assert a.shown["flipped"] is True and a.shown["left"] == "very comfortable"


def test_continuum_by_keyboard_and_clamped() -> None:
    form = Form(COMFORT, plan(COMFORT), SIZE, onset=0.0)
    key(pygame.K_RIGHT)  # places the marker at 0 (a key press of the participant, recorded)
    pump(form, 1.0)
    for _ in range(12):
        key(pygame.K_RIGHT, pygame.KMOD_LSHIFT)  # +10 each, clamped at +100
    key(pygame.K_LEFT)
    pump(form, 2.0)
    key(pygame.K_RETURN)
    pump(form, 3.0)
    (a,) = form.answers()
    assert a.value == 99.0 and a.history[0] == (1.0, 0.0) and max(v for _, v in a.history) == 100.0


def test_categorical_by_mouse_and_keyboard() -> None:
    form = Form(FORCE, plan(FORCE), SIZE, onset=0.0)
    click(form.box_center("force", 2))  # "high"
    pump(form, 0.8)
    assert form.answers()[0].value == 3.0
    key(pygame.K_DOWN)  # -> "too high (not controllable)"
    pump(form, 1.6)
    key(pygame.K_KP_ENTER)
    pump(form, 2.0)
    (a,) = form.answers()
    assert form.done and a.value == 4.0 and a.rt_s == pytest.approx(1.6) and FORCE.valid(a.value)
    form = Form(FORCE, plan(FORCE), SIZE, onset=0.0)
    key(pygame.K_1)
    key(pygame.K_RETURN)
    pump(form, 0.5)
    assert form.done and form.answers()[0].value == 1.0


def test_display_in_process_sends_answers_to_the_outbox() -> None:
    """The display's own frame step: command in, events through the queue, answers out."""
    inbox, outbox = queue.Queue(), queue.Queue()
    d = Display(None, inbox, outbox, {"video_driver": "dummy"})
    d.open()
    try:
        key(pygame.K_1)  # typed before the page appeared (during a pause screen): must not answer it
        key(pygame.K_RETURN)
        inbox.put({"cmd": "questionnaire", "id": "c1/godspeed", "instrument": "godspeed_v", "seed": 5})
        assert d.step(now=50.0)
        form = d.scr.form
        assert not form.done and all(it.shown_value is None for it in form.items)
        for it in form.items:
            click(form.box_center(it.item_id, 1))
        assert d.step(now=51.0)
        click(form.button.center)
        assert d.step(now=52.0)
        msgs = []
        while not outbox.empty():
            msgs.append(outbox.get())
        (m,) = [m for m in msgs if m["type"] == "answers"]
        assert m["id"] == "c1/godspeed" and m["submitted_s"] == pytest.approx(2.0) and m["refused"] == 0
        answers = [Answer.from_dict(a) for a in m["answers"]]
        assert [a.value for a in answers] == [2.0, 2.0, 2.0] and all(a.rt_s == pytest.approx(1.0) for a in answers)
        assert answers[0].shown["order"] == plan(GODSPEED, 5).order
        assert any(m["type"] == "alive" for m in msgs)
        inbox.put({"cmd": "nonsense"})
        assert d.step(now=53.0)  # a bad command is reported, not fatal
        assert outbox.get()["type"] == "error"
        inbox.put({"cmd": "quit"})
        assert not d.step(now=54.0)
    finally:
        d.close()
        pygame.display.init()
        pygame.display.set_mode(SIZE)


def test_terminal_questionnaire_with_invalid_input_and_flipped_poles() -> None:
    clock = iter([0.0, 2.0, 7.25]).__next__  # onset, then one read per accepted answer
    out = io.StringIO()
    pres = Presentation(
        ["agitated_calm", "anxious_relaxed", "quiescent_surprised"], {"agitated_calm": True, "anxious_relaxed": False}
    )
    answers = ask_terminal(GODSPEED, pres, io.StringIO("7\n1\n\nn\n\ny\nx\n4\n"), out, clock)
    text = out.getvalue()
    assert "Calm  1 2 3 4 5  Agitated" in text and "not valid: '7'" in text and "not valid: 'x'" in text
    assert text.count("leave this item empty?") == 2  # "n" re-asks the item, "y" skips it
    assert "Perceived safety" not in text and "--- Questions ---" in text
    a = {x.item: x for x in answers}
    assert a["agitated_calm"].value == 5.0 and a["agitated_calm"].rt_s == 2.0  # shown 1 = "Calm" = 5
    assert a["anxious_relaxed"].value is None  # skipped (godspeed_v is not required)
    assert a["quiescent_surprised"].value == 4.0 and a["quiescent_surprised"].rt_s == 7.25
    assert a["quiescent_surprised"].shown == {
        "position": 2, "flipped": False, "order": pres.order, "medium": "terminal", "left": "Quiescent",
        "right": "Surprised",
    }  # fmt: skip


def test_terminal_continuum_and_categorical_required() -> None:
    (a,) = ask_terminal(COMFORT, plan(COMFORT), io.StringIO("\n150\n-35.5\n"), io.StringIO())
    assert a.value == -35.5 and a.history[0][1] == -35.5  # empty and out-of-range are re-asked (required)
    (b,) = ask_terminal(FORCE, plan(FORCE), io.StringIO("0\n2\n"), io.StringIO())
    assert b.value == 2.0
    with pytest.raises(UserError, match=r"^<input>: input ended before 'exp1_force_rating'"):
        ask_terminal(FORCE, plan(FORCE), io.StringIO("9\n"), io.StringIO())


def test_answer_roundtrip() -> None:
    a = Answer("comfort_continuum", "comfort", -12.5, {"position": 0, "flipped": True}, 3.2, [(1.0, 4.0), (3.2, -12.5)])
    assert Answer.from_dict(a.to_dict()) == a


def test_keyboard_help_is_drawn_on_every_page() -> None:
    """The footer names the keys: a page with the help line differs from the same page without it."""
    from experiment.ui import questionnaire as q

    r = Renderer(DisplayConfig())
    for inst in (GODSPEED, COMFORT, FORCE):
        form = Form(inst, plan(inst), SIZE, onset=0.0)
        with_help = pygame.Surface(SIZE)
        form.draw(with_help, r)
        saved = dict(q.KEY_HELP)
        try:
            q.KEY_HELP[inst.type] = ""
            without = pygame.Surface(SIZE)
            form.draw(without, r)
        finally:
            q.KEY_HELP.update(saved)
        bottom = pygame.Rect(0, SIZE[1] - 40, SIZE[0], 40)
        assert pygame.image.tobytes(with_help.subsurface(bottom), "RGB") != pygame.image.tobytes(
            without.subsurface(bottom), "RGB"
        )
        assert "Enter continue" in q.KEY_HELP[inst.type]

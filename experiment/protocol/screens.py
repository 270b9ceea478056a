"""The docs' screenshots: every participant screen as ``phri run`` shows it with a protocol, one PNG each.

``SDL_VIDEODRIVER=dummy python -m experiment.protocol.screens docs/screens`` regenerates ``docs/screens``. It lives in
the protocol layer because it loads a protocol; the drawing itself is :mod:`experiment.ui.render`'s."""

from __future__ import annotations

from pathlib import Path

from experiment.protocol.instruments import load_instrument
from experiment.protocol.loader import load_protocol
from experiment.resources import data_dir
from experiment.ui.answers import plan
from experiment.ui.questionnaire import Form
from experiment.ui.render import (
    END_MESSAGE,
    EXAMPLE_STATE,
    PAUSE,
    READY_FOOTER,
    STOP_MESSAGE,
    WELCOME_TITLE,
    Renderer,
    block_title,
    from_protocol,
    pygame,
)

SHIPPED_PROTOCOL = data_dir("protocols") / "exp2.yaml"


def render_examples(out_dir: str | Path, protocol: str | Path = SHIPPED_PROTOCOL) -> list[Path]:
    """Render one PNG of every screen into ``out_dir`` (the docs' screenshots) as ``phri run`` shows them with
    ``protocol`` (default: the shipped protocols/exp2.yaml): its display settings, colours, target geometry and
    texts, the runner's titles and footers. Returns the paths written."""
    proto = load_protocol(protocol)
    cfg = from_protocol(proto.display, proto.targets if proto.task == "targets" else None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    r, rp = Renderer(cfg), Renderer(cfg.model_copy(update={"pilot": True}))
    surf = pygame.Surface(cfg.size)
    paths: list[Path] = []

    def save(name: str) -> None:
        paths.append(out / f"{name}.png")
        pygame.image.save(surf, str(paths[-1]))

    state = {**EXAMPLE_STATE, "px": 0.6 * cfg.radius_m, "py": 0.8 * cfg.radius_m}
    r.game(surf, state, {0: 1, 1: 2})
    save("game")
    rp.game(surf, state, {0: 1, 1: 2})
    save("game_pilot")
    r.exp1(surf, {"px": 0.004, "py": -0.003})
    save("exp1")
    r.text(surf, WELCOME_TITLE, proto.procedure.welcome or "", READY_FOOTER)
    save("welcome")
    cid = proto.conditions[0].id
    r.text(surf, block_title(1, len(proto.conditions)), proto.instructions(cid), READY_FOOTER)
    save("instructions")
    r.text(surf, PAUSE["title"], PAUSE["text"], PAUSE["footer"])
    save("pause")
    r.text(surf, "", STOP_MESSAGE)
    save("stopped")
    r.text(surf, "", END_MESSAGE)
    save("end")
    for iid in ("godspeed_v", "comfort_continuum", "exp1_force_rating"):
        inst = load_instrument(iid)
        form = Form(inst, plan(inst, 7), cfg.size, 0.0, cfg.continuum_px)
        r.questionnaire(surf, form), save(iid)
    inst = load_instrument("comfort_continuum")
    form = Form(inst, plan(inst), cfg.size, 0.0, cfg.continuum_px)
    form.handle(pygame.event.Event(pygame.MOUSEBUTTONDOWN, pos=form.line_point("comfort", 40.0), button=1), 1.0)
    r.questionnaire(surf, form)
    save("comfort_continuum_placed")
    return paths


if __name__ == "__main__":
    import sys

    for p in render_examples(sys.argv[1] if len(sys.argv) > 1 else "docs/screens"):
        print(p)

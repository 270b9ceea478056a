"""The questionnaires in the experimenter's terminal: for ``--no-display`` and when the display process dies.

Same presentation (item order, pole sides) and the same :class:`~experiment.ui.answers.Answer` records as the
screen; ``shown["medium"]`` is ``"terminal"``. Reads one line per item from a given input stream (the
experimenter types what the participant says). Invalid input is re-asked; an empty line skips an item when the
instrument is not required.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

from experiment.errors import UserError
from experiment.protocol.instruments import Instrument
from experiment.ui.answers import Answer, Presentation, plan, poles_shown, to_item_value


def _prompt_line(inst: Instrument, item_id: str, flipped: bool, k: int, n: int) -> tuple[str, str]:
    """(question text, hint of accepted input)."""
    left, right = poles_shown(inst, item_id, flipped)
    lo, hi = inst.bounds
    if inst.type == "semantic_differential":
        boxes = " ".join(str(int(v)) for v in range(int(lo), int(hi) + 1))
        return f"[{k}/{n}] {left}  {boxes}  {right}", f"{int(lo)}..{int(hi)}"
    if inst.type == "continuum":
        return f"[{k}/{n}] {left} ({lo:g}) ... {right} ({hi:+g})", f"a number {lo:g}..{hi:g}"
    opts = "  ".join(f"{j + 1} {o.label}" for j, o in enumerate(inst.options))
    return f"[{k}/{n}] {opts}", f"1..{len(inst.options)}"


def _parse(inst: Instrument, text: str) -> float | None:
    """Shown value typed by the experimenter, or None when invalid."""
    try:
        x = float(text)
    except ValueError:
        return None
    lo, hi = inst.bounds
    if inst.type == "continuum":
        return x if lo <= x <= hi else None
    if not x.is_integer():
        return None
    if inst.type == "semantic_differential":
        return x if lo <= x <= hi else None
    j = int(x) - 1
    return float(inst.options[j].value) if 0 <= j < len(inst.options) else None


def ask_terminal(
    instrument: Instrument,
    presentation: Presentation | None = None,
    stdin: TextIO | None = None,
    stdout: TextIO | None = None,
    clock: Callable[[], float] = time.monotonic,
    seed: int | None = None,
) -> list[Answer]:
    """Ask every item of ``instrument`` on the terminal; answers in the instrument's file order.

    ``rt_s`` is measured from the questionnaire's first prompt to the line that answered the item (s).
    Raises UserError when the input stream ends before the questionnaire is complete.
    """
    stdin = sys.stdin if stdin is None else stdin
    stdout = sys.stdout if stdout is None else stdout
    pres = presentation or plan(instrument, seed)
    inst = instrument
    n = len(pres.order)
    onset = clock()
    print(f"--- {inst.participant_title} ---", file=stdout)
    if inst.instructions:
        print(inst.instructions, file=stdout)
    out: dict[str, Answer] = {}
    for k, item_id in enumerate(pres.order):
        flipped = pres.flipped.get(item_id, False)
        question, hint = _prompt_line(inst, item_id, flipped, k + 1, n)
        skip = "" if inst.required else ", empty = skip"
        while True:
            print(f"{question}\n  ({hint}{skip}) > ", end="", file=stdout, flush=True)
            line = stdin.readline()
            if line == "":
                raise UserError(f"{getattr(stdin, 'name', '<input>')}: input ended before '{inst.id}' was complete")
            text = line.strip()
            if text == "" and not inst.required:
                print("  leave this item empty? (y = skip it, anything else = answer it) > ", end="", file=stdout)
                stdout.flush()
                if stdin.readline().strip().lower() in ("y", "yes"):
                    value, t = None, None
                    break
                continue
            shown = _parse(inst, text)
            if shown is None:
                print(f"  not valid: {text!r}; expected {hint}", file=stdout)
                continue
            t = clock() - onset
            value = shown if inst.type == "categorical" else to_item_value(inst, shown, flipped)
            break
        left, right = poles_shown(inst, item_id, flipped)
        out[item_id] = Answer(
            instrument=inst.id,
            item=item_id,
            value=value,
            shown={
                "position": k,
                "flipped": flipped,
                "order": list(pres.order),
                "medium": "terminal",
                "left": left,
                "right": right,
            },
            rt_s=None if t is None else round(t, 6),
            history=[] if value is None or t is None else [(t, value)],
        )
    return [out[i.id] for i in inst.items]

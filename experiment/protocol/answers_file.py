"""The scripted answers file (``phri run --answers``, format ``phri-answers/1``) and the answers it gives.

:class:`ScriptedAnswers` reads and checks the file against the instruments; :func:`presentation_of` is the drawn
presentation of an instrument in a condition; :func:`answers_from_values` turns scripted or simulated values into
the :class:`~experiment.ui.answers.Answer` rows the session stores.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from experiment.errors import UserError
from experiment.protocol.instruments import Instrument, load_instrument
from experiment.protocol.ordering import ConditionDraw
from experiment.protocol.yamlpos import read_yaml
from experiment.ui.answers import Answer, Presentation

ANSWERS_FORMAT = "phri-answers/1"


class ScriptedAnswers:
    """Answers from a YAML/JSON file (``--answers``)::

        format: phri-answers/1
        default: {godspeed_v: {anxious_relaxed: 4, agitated_calm: 4, quiescent_surprised: 2},
                  comfort_continuum: {comfort: 30}}
        conditions:                       # per condition id, replacing the default's instruments
          d: {comfort_continuum: {comfort: -80}}
        participants:                     # per participant, then per condition id
          P02: {a: {comfort_continuum: {comfort: 10}}}

    A value may be null (not answered; refused for required instruments). Values are on the item's own
    orientation and checked against the instrument.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        text, doc = read_yaml(self.path, "answers file")
        assert isinstance(doc, dict)
        if doc.get("format") != ANSWERS_FORMAT:
            raise UserError(f"{self.path}: format: must be {ANSWERS_FORMAT!r}, got {doc.get('format')!r}")
        unknown = set(doc) - {"format", "default", "conditions", "participants"}
        if unknown:
            raise UserError(f"{self.path}: {sorted(unknown)[0]}: unknown key")
        self.default = self._block(doc.get("default") or {}, "default")
        self.conditions = {str(c): self._block(b, f"conditions.{c}") for c, b in (doc.get("conditions") or {}).items()}
        self.participants: dict[str, dict[str, dict]] = {}
        for p, conds in (doc.get("participants") or {}).items():
            if not isinstance(conds, dict):
                raise UserError(f"{self.path}: participants.{p}: expected a mapping of condition ids")
            self.participants[str(p)] = {str(c): self._block(b, f"participants.{p}.{c}") for c, b in conds.items()}
        self.sha256 = hashlib.sha256(text.encode()).hexdigest()

    def _block(self, block: Any, loc: str) -> dict[str, dict[str, float | None]]:
        if not isinstance(block, dict):
            raise UserError(f"{self.path}: {loc}: expected a mapping instrument -> {{item: value}}")
        out: dict[str, dict[str, float | None]] = {}
        for qid, items in block.items():
            try:
                inst = load_instrument(str(qid))
            except UserError as exc:
                raise UserError(f"{self.path}: {loc}.{qid}: unknown instrument ({exc})") from None
            if not isinstance(items, dict):
                raise UserError(f"{self.path}: {loc}.{qid}: expected a mapping item -> value")
            ids = {i.id for i in inst.items}
            vals: dict[str, float | None] = {}
            for item, v in items.items():
                where = f"{self.path}: {loc}.{qid}.{item}"
                if item not in ids:
                    raise UserError(f"{where}: {qid} has no item {item!r}")
                if v is None:
                    if inst.required:
                        raise UserError(f"{where}: {qid} must be answered (required)")
                    vals[item] = None
                    continue
                if isinstance(v, bool) or not isinstance(v, int | float) or not inst.valid(float(v)):
                    raise UserError(f"{where}: {v!r} is not a valid answer of {qid}")
                vals[item] = float(v)
            out[str(qid)] = vals
        return out

    def values(self, participant: str, cid: str, inst: Instrument) -> dict[str, float | None]:
        """The scripted answers of one administration; every item must be given somewhere."""
        for src, name in (
            (self.participants.get(participant, {}).get(cid, {}), f"participants.{participant}.{cid}"),
            (self.conditions.get(cid, {}), f"conditions.{cid}"),
            (self.default, "default"),
        ):
            if inst.id in src:
                vals = src[inst.id]
                missing = [i.id for i in inst.items if i.id not in vals]
                if missing:
                    raise UserError(f"{self.path}: {name}.{inst.id}: missing item(s) {', '.join(missing)}")
                return vals
        raise UserError(f"{self.path}: no answers for {inst.id} (condition {cid}); add it to default or conditions")


def presentation_of(cd: ConditionDraw, qid: str, inst: Instrument) -> Presentation:
    """The drawn presentation (item order, flipped poles) of instrument ``qid`` in condition ``cd``."""
    for q in cd.questionnaires:
        if q.instrument == qid:
            ids = [i.id for i in inst.items]  # QuestionnaireDraw.flipped is in the instrument's file order
            return Presentation(order=list(q.item_order), flipped=dict(zip(ids, q.flipped, strict=True)))
    ids = [i.id for i in inst.items]
    return Presentation(order=ids, flipped=dict.fromkeys(ids, False))


def answers_from_values(
    inst: Instrument, pres: Presentation, values: Mapping[str, float | None], medium: str
) -> list[Answer]:
    """The :class:`~experiment.ui.answers.Answer` rows of ``values`` (scripted or simulated) as if shown with
    ``pres`` on ``medium``."""
    out = []
    for item in inst.items:
        v = values.get(item.id)
        shown = {
            "position": pres.order.index(item.id) if item.id in pres.order else None,
            "flipped": bool(pres.flipped.get(item.id, False)),
            "order": list(pres.order),
            "medium": medium,
        }
        out.append(Answer(inst.id, item.id, None if v is None else float(v), shown, None, []))
    return out

"""The Answer record that the on-screen and the terminal questionnaires both produce, and the presentation plan.

Value convention (as in :mod:`experiment.protocol.instruments`): ``value`` is on the item's own orientation,
1 (or ``scale.min``) = the item's ``left`` pole as written in the file, even when the display showed the poles
swapped. The presentation (order on screen, which items were flipped) goes into ``shown`` so nothing is lost.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from experiment.errors import UserError
from experiment.protocol.instruments import Instrument


@dataclass(frozen=True)
class Answer:
    """One item's answer.

    ``value``: on the item's own orientation, ``None`` when skipped. ``shown``: ``{"position": index on screen
    (0 = top/first), "flipped": poles swapped on screen?, "order": item ids as shown, "medium": "screen" |
    "terminal"}``. ``rt_s``: seconds from the questionnaire's onset to the participant's last change of this item
    (``None`` when skipped). ``history``: ``[(t_s, value), ...]`` every change (for the continuum every movement
    of the marker), ``t_s`` since onset, values on the item's own orientation.
    """

    instrument: str
    item: str
    value: float | None
    shown: dict[str, Any]
    rt_s: float | None
    history: list[tuple[float, float]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (for queues and ratings.tsv writers)."""
        return {
            "instrument": self.instrument,
            "item": self.item,
            "value": self.value,
            "shown": dict(self.shown),
            "rt_s": self.rt_s,
            "history": [[float(t), float(v)] for t, v in self.history],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Answer:
        """Inverse of :meth:`to_dict`."""
        return cls(
            instrument=str(d["instrument"]),
            item=str(d["item"]),
            value=None if d["value"] is None else float(d["value"]),
            shown=dict(d["shown"]),
            rt_s=None if d["rt_s"] is None else float(d["rt_s"]),
            history=[(float(t), float(v)) for t, v in d.get("history", [])],
        )


@dataclass(frozen=True)
class Presentation:
    """How an instrument is shown: item order (ids, first = top) and which items have their poles swapped."""

    order: list[str]
    flipped: dict[str, bool]

    def to_dict(self) -> dict[str, Any]:
        return {"order": list(self.order), "flipped": dict(self.flipped)}


def plan(
    instrument: Instrument,
    seed: int | np.random.Generator | None = None,
    order: list[str] | None = None,
    flipped: dict[str, bool] | None = None,
) -> Presentation:
    """The presentation of ``instrument``: ``order``/``flipped`` as given by the protocol, else drawn from ``seed``
    as the instrument's ``randomize`` block allows (item_order, pole_side); file order and no flips otherwise.

    Raises UserError when a given order/flip names unknown items or does not list every item exactly once.
    """
    ids = [i.id for i in instrument.items]
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    where = f"questionnaires/{instrument.id}.yaml"
    if order is None:
        order = [ids[k] for k in rng.permutation(len(ids))] if instrument.randomize.item_order else list(ids)
    elif sorted(order) != sorted(ids):
        raise UserError(f"{where}: presentation order {order} must list each of the items {ids} exactly once")
    if flipped is None:
        can_flip = instrument.randomize.pole_side and instrument.type != "categorical"
        flipped = {i: bool(rng.integers(2)) if can_flip else False for i in ids}
    else:
        unknown = set(flipped) - set(ids)
        if unknown:
            raise UserError(f"{where}: presentation flips unknown items {sorted(unknown)}")
        if instrument.type == "categorical" and any(flipped.values()):
            raise UserError(f"{where}: a categorical instrument cannot have its poles flipped")
        flipped = {i: bool(flipped.get(i, False)) for i in ids}
    return Presentation(order=list(order), flipped=flipped)


def to_item_value(instrument: Instrument, shown_value: float, flipped: bool) -> float:
    """Map a value read off the screen (1/min = the pole shown on the left) to the item's own orientation."""
    if not flipped:
        return float(shown_value)
    lo, hi = instrument.bounds
    return float(lo + hi - shown_value)


def poles_shown(instrument: Instrument, item_id: str, flipped: bool) -> tuple[str, str]:
    """(left label, right label) as shown on screen."""
    item = next(i for i in instrument.items if i.id == item_id)
    return (item.right, item.left) if flipped else (item.left, item.right)

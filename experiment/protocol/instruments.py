"""Questionnaire instruments are data (``questionnaires/*.yaml``); this module loads, validates and scores them.

Value convention: an answer is stored on the item's own orientation (1 = the item's ``left`` pole as written in
the file), whatever side the display showed it on; reversal (``x -> min + max - x``) happens only in scoring.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from experiment.errors import UserError
from experiment.protocol.yamlpos import format_loc, line_of, read_yaml
from experiment.resources import data_dir

QUESTIONNAIRE_DIR = data_dir("questionnaires")  # experiment.resources: checkout, wheel or PHRI_QUESTIONNAIRES_DIR


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Scale(_Strict):
    min: float
    max: float

    @model_validator(mode="after")
    def _ordered(self) -> Scale:
        if not self.min < self.max:
            raise ValueError("scale.min must be < scale.max")
        return self


class Item(_Strict):
    id: str = Field(pattern=r"^[a-z][a-z0-9_]*$")
    left: str
    right: str
    reverse: bool = False


class Option(_Strict):
    value: int
    label: str


class Randomize(_Strict):
    item_order: bool = False
    pole_side: bool = False


class Score(_Strict):
    method: Literal["mean"] = "mean"
    items: list[str]
    missing: Literal["any"] = "any"


class Instrument(_Strict):
    """One questionnaire: semantic differentials, a continuum line, or ordered categories."""

    id: str = Field(pattern=r"^[a-z][a-z0-9_]*$")
    version: int
    title: str  # the construct's name: in the data and the docs, never on the participant's screen
    participant_title: str = "Questions"  # what the participant reads above the page (neutral by default)
    instructions: str = ""
    type: Literal["semantic_differential", "continuum", "categorical"]
    scale: Scale | None = None
    options: list[Option] = []
    randomize: Randomize = Randomize()
    required: bool = True
    items: list[Item]
    scores: dict[str, Score] = {}

    @model_validator(mode="after")
    def _consistent(self) -> Instrument:
        if self.type == "categorical":
            if len(self.options) < 2:
                raise ValueError("a categorical instrument needs at least 2 options")
        elif self.scale is None:
            raise ValueError(f"a {self.type} instrument needs a scale")
        ids = [i.id for i in self.items]
        if len(set(ids)) != len(ids):
            raise ValueError("item ids must be unique")
        for name, sc in self.scores.items():
            unknown = set(sc.items) - set(ids)
            if unknown:
                raise ValueError(f"score {name} names unknown items {sorted(unknown)}")
        return self

    @property
    def bounds(self) -> tuple[float, float]:
        """Smallest and largest valid value."""
        if self.type == "categorical":
            vals = [o.value for o in self.options]
            return float(min(vals)), float(max(vals))
        assert self.scale is not None
        return self.scale.min, self.scale.max

    def valid(self, value: float) -> bool:
        """True when ``value`` is an allowed answer (on the item's own orientation)."""
        lo, hi = self.bounds
        if self.type == "categorical":
            return value in {o.value for o in self.options}
        if self.type == "semantic_differential":
            return float(value).is_integer() and lo <= value <= hi
        return lo <= value <= hi

    def reversed_value(self, item_id: str, value: float) -> float:
        """The value after the item's reverse keying (``min + max - x`` for reverse items)."""
        item = next(i for i in self.items if i.id == item_id)
        lo, hi = self.bounds
        return lo + hi - value if item.reverse else value

    def score(self, name: str, answers: dict[str, float | None]) -> float:
        """Score ``name`` from ``{item_id: value or None/NaN}``; NaN when any of its items is missing."""
        sc = self.scores[name]
        vals = []
        for item_id in sc.items:
            v = answers.get(item_id)
            if v is None or (isinstance(v, float) and np.isnan(v)):
                return float("nan")
            vals.append(self.reversed_value(item_id, float(v)))
        return float(np.mean(vals))


def instrument_doc(inst: Instrument) -> dict:
    """What the study tree records about an instrument (session.json ``instruments``; the BIDS beh sidecar
    describes each item from it): title, version, type, valid range, options and per item its anchors and
    reverse keying."""
    lo, hi = inst.bounds
    return {
        "title": inst.title,
        "version": inst.version,
        "type": inst.type,
        "min": lo,
        "max": hi,
        "options": {str(o.value): o.label for o in inst.options},
        "items": {i.id: {"left": i.left, "right": i.right, "reverse": i.reverse} for i in inst.items},
    }


def load_instrument(name_or_path: str | Path) -> Instrument:
    """Load an instrument by id (from ``questionnaires/``) or by path; errors name file, line and field.

    Each file is parsed once per state (modification time and size): thousands of simulated participants
    (``phri power``) do not re-read the YAML; every call returns its own copy."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        if not str(name_or_path).isidentifier():
            raise UserError(f"{name_or_path}: not an instrument id")
        path = QUESTIONNAIRE_DIR / f"{name_or_path}.yaml"
    try:
        st = path.stat()
    except OSError:
        return parse_instrument(path)  # reports the missing / unreadable file
    return parsed_instrument(str(path), st.st_mtime_ns, st.st_size).model_copy(deep=True)


@functools.lru_cache(maxsize=128)
def parsed_instrument(path: str, mtime_ns: int, size: int) -> Instrument:
    """:func:`parse_instrument` memoised per file state (use :func:`load_instrument`, which copies)."""
    return parse_instrument(Path(path))


def parse_instrument(path: Path) -> Instrument:
    """Read and validate one instrument file (no cache)."""
    text, raw = read_yaml(path, "instrument", mapping=False)
    try:
        return Instrument.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(err["loc"])
        field = format_loc(loc)
        line = line_of(text, loc)
        raise UserError(f"{path}:{line if line else 1}: {field}: {err['msg']}") from exc

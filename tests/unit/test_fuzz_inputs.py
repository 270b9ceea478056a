"""Fuzz the protocol loader and the ratings import with hypothesis: only UserError may escape, never another
exception; what is accepted is valid.

Bounded for CI (``PHRI_FUZZ_EXAMPLES``, default 120 examples per test, no deadline; the whole file runs in
seconds). The long version: ``PHRI_FUZZ_EXAMPLES=5000 .venv/bin/python -m pytest tests/unit/test_fuzz_inputs.py``.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analysis.load import read_ratings_csv
from experiment.errors import UserError
from experiment.protocol.loader import load_protocol, parse_protocol
from tests.bad_inputs.ratings.make_ratings import HEADER, ROWS
from tests.paths import ROOT as REPO

PROTOCOLS = {p.name: p.read_text(encoding="utf-8") for p in sorted((REPO / "protocols").glob("*.yaml"))}
RATINGS_ROWS = ROWS[:6]  # the corpus's valid rows: two participants, six conditions

FUZZ = settings(
    max_examples=int(os.environ.get("PHRI_FUZZ_EXAMPLES", "120")),
    deadline=None,
    database=None,  # no .hypothesis/ folder written into the checkout
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    derandomize=os.environ.get("PHRI_FUZZ_RANDOM", "0") != "1",  # CI: the same examples every run
)

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**12), max_value=10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["a", "b", "P01", "exp2", "targets", "pulses", "sim", "can", "1.0e+4", "1e4", "..", "/etc"]),
)
values = st.recursive(
    scalars,
    lambda kids: st.one_of(st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=8), kids, max_size=4)),
    max_leaves=12,
)


def _protocol_ok(text: str, name: str = "fuzz.yaml") -> None:
    """parse_protocol either accepts ``text`` or raises a one-line UserError naming the file."""
    try:
        proto = parse_protocol(text, REPO / "protocols" / name)
    except UserError as exc:
        msg = str(exc)
        assert msg.startswith(str(REPO / "protocols" / name)) or "questionnaire" in msg or "constraints" in msg, msg
        assert "\n" not in msg, msg
        return
    assert proto.conditions, "accepted a protocol without conditions"


# -- protocol loader ---------------------------------------------------------------------------------------------
@FUZZ
@given(st.text(max_size=400))
def test_random_text_into_protocol_loader(text: str) -> None:
    _protocol_ok(text)


@FUZZ
@given(values)
def test_random_yaml_documents_into_protocol_loader(doc: Any) -> None:
    _protocol_ok(yaml.safe_dump(doc, allow_unicode=True))


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def mutated_protocol(draw: st.DrawFn) -> str:
    """A valid protocol from protocols/ with 1-3 structural mutations: a value replaced, a key deleted, an
    unknown key added, or a list item duplicated."""
    name = draw(st.sampled_from(sorted(PROTOCOLS)))
    doc = yaml.safe_load(PROTOCOLS[name])
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(doc) if p]
        path = draw(st.sampled_from(paths))
        parent = doc
        for part in path[:-1]:
            parent = parent[part]
        key = path[-1]
        op = draw(st.sampled_from(["replace", "delete", "add", "duplicate"]))
        if op == "replace":
            parent[key] = draw(values)
        elif op == "delete":
            del parent[key]
        elif op == "add" and isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=8))] = draw(values)
        elif op == "duplicate" and isinstance(parent, list):
            parent.append(parent[key])
    return yaml.safe_dump(doc, allow_unicode=True, sort_keys=False)


@FUZZ
@given(mutated_protocol())
@pytest.mark.slow
def test_mutated_protocols_into_protocol_loader(text: str) -> None:
    _protocol_ok(text)


@st.composite
def text_mutation(draw: st.DrawFn) -> str:
    """A protocol file's text with 1-4 character-level edits (delete, insert, replace a span)."""
    text = PROTOCOLS[draw(st.sampled_from(sorted(PROTOCOLS)))]
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(text)))
        j = min(len(text), i + draw(st.integers(0, 12)))
        text = text[:i] + draw(st.text(max_size=6, alphabet=st.characters(codec="utf-8"))) + text[j:]
    return text


@FUZZ
@given(text_mutation())
def test_text_mutations_into_protocol_loader(text: str) -> None:
    _protocol_ok(text)


@settings(FUZZ, max_examples=max(20, FUZZ.max_examples // 4))
@given(st.binary(max_size=300))
def test_random_bytes_through_load_protocol(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "p.yaml"
        p.write_bytes(data)
        try:
            load_protocol(p)
        except UserError as exc:
            assert str(exc).startswith(str(p)) and "\n" not in str(exc)


# -- ratings import -----------------------------------------------------------------------------------------------
CELL_JUNK = st.one_of(
    st.text(max_size=8),
    st.sampled_from(
        ["", " ", "nan", "NA", "inf", "-inf", "1e999", "0", "6", "-101", "2.5", "P01", "a", '"', ",", "\t"]
    ),
    st.integers(-300, 300).map(str),
    st.floats().map(repr),
)


@st.composite
def mutated_csv(draw: st.DrawFn) -> bytes:
    """The valid ratings CSV with 1-4 mutations: a cell replaced, a row deleted/duplicated/truncated, a header
    cell replaced, or random bytes inserted."""
    rows = [HEADER.split(",")] + [r.split(",") for r in RATINGS_ROWS]
    raw_edits: list[tuple[int, bytes]] = []
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["cell", "cell", "cell", "delete", "duplicate", "truncate", "header", "bytes"]))
        r = draw(st.integers(0, len(rows) - 1))
        if op in ("cell", "header"):
            r = 0 if op == "header" else r
            c = draw(st.integers(0, len(rows[r]) - 1)) if rows[r] else 0
            if rows[r]:
                rows[r][c] = draw(CELL_JUNK)
        elif op == "delete" and len(rows) > 1:
            rows.pop(r)
        elif op == "duplicate":
            rows.append(list(rows[r]))
        elif op == "truncate":
            rows[r] = rows[r][: draw(st.integers(0, len(rows[r])))]
        else:
            raw_edits.append((draw(st.integers(0, 400)), draw(st.binary(min_size=1, max_size=4))))
    data = ("\n".join(",".join(r) for r in rows) + "\n").encode("utf-8")
    for at, junk in raw_edits:
        at = min(at, len(data))
        data = data[:at] + junk + data[at:]
    return data


def _ratings_ok(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "ratings.csv"
        p.write_bytes(data)
        try:
            study = read_ratings_csv(p)
        except UserError as exc:
            msg = str(exc)
            assert msg.startswith(f"{p}:") and "\n" not in msg, msg
            return
    # accepted: every stored answer is a valid answer or missing, one row per participant x condition
    df = study.ratings
    assert not df.duplicated(["participant", "condition"]).any()
    for item in study.items:
        inst = next(i for i in study.instruments.values() if item in {it.id for it in i.items})
        vals = df[item].to_numpy()
        assert all(math.isnan(v) or inst.valid(v) for v in vals), (item, vals)


@FUZZ
@given(mutated_csv())
def test_mutated_csv_into_ratings_import(data: bytes) -> None:
    _ratings_ok(data)


@settings(FUZZ, max_examples=max(20, FUZZ.max_examples // 4))
@given(st.binary(max_size=400))
def test_random_bytes_into_ratings_import(data: bytes) -> None:
    _ratings_ok(data)


@FUZZ
@given(st.lists(st.lists(CELL_JUNK, min_size=0, max_size=11), min_size=1, max_size=6))
def test_random_rows_under_valid_header(rows: list[list[str]]) -> None:
    text = HEADER + "\n" + "\n".join(",".join(r) for r in rows) + "\n"
    _ratings_ok(text.encode("utf-8"))

"""Order policies and seeded draws: Williams balance, determinism, participants differ, stream independence."""

from __future__ import annotations

import itertools
from collections import Counter

import pytest

from experiment.protocol.loader import load_protocol, parse_protocol
from experiment.protocol.ordering import draw, draw_order, latin_square_order, williams_square
from experiment.protocol.schema import TargetsProtocol
from tests.paths import PROTOCOLS


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6, 8])
def test_williams_square_is_balanced(n: int) -> None:
    rows = williams_square(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    for row in rows:
        assert sorted(row) == list(range(n))
    for pos in range(n):  # every condition equally often in every position
        assert Counter(r[pos] for r in rows) == Counter({c: len(rows) // n for c in range(n)})
    pairs = Counter((r[i], r[i + 1]) for r in rows for i in range(n - 1))
    expected = len(rows) * (n - 1) // (n * (n - 1))
    assert set(pairs) == set(itertools.permutations(range(n), 2)) and set(pairs.values()) == {expected}


def test_exp2_latin_square_over_four_participants() -> None:
    p = load_protocol(PROTOCOLS / "exp2.yaml")
    orders = [draw_order(p, f"P{k:02d}") for k in range(1, 5)]
    assert len({tuple(o) for o in orders}) == 4
    for pos in range(4):
        assert sorted(o[pos] for o in orders) == ["a", "b", "c", "d"]
    adjacent = Counter((o[i], o[i + 1]) for o in orders for i in range(3))
    assert len(adjacent) == 12 and set(adjacent.values()) == {1}
    assert draw_order(p, "P05") == orders[0] and draw_order(p, "P0008") == orders[3]
    assert latin_square_order(["a", "b", "c", "d"], "P01") == ["a", "b", "d", "c"]


def test_fixed_order_exp1_is_1_2_3_for_everyone() -> None:
    p = load_protocol(PROTOCOLS / "exp1.yaml")
    assert {tuple(draw_order(p, f"P{k:02d}")) for k in range(1, 20)} == {("1", "2", "3")}


def test_draws_are_deterministic_and_depend_on_seed_and_participant() -> None:
    p = load_protocol(PROTOCOLS / "exp2.yaml")
    a, b = draw(p, "P07").to_dict(), draw(p, "P07").to_dict()
    assert a == b
    others = [draw(p, f"P{k:02d}") for k in range(1, 17)]
    firsts = {tuple(c.first_target for c in d.conditions) for d in others}
    dirs = {tuple(c.direction for c in d.conditions) for d in others}
    assert len(firsts) > 8 and len(dirs) > 4  # participants differ
    assert len({c.task_seed for d in others for c in d.conditions}) == 64
    reseeded = parse_protocol(p.text.replace("seed: 20130502", "seed: 20130503"), "p.yaml")
    assert draw(reseeded, "P07").to_dict()["conditions"] != a["conditions"]
    assert draw(reseeded, "P07").order == draw(p, "P07").order  # the Latin square does not use the seed


def test_random_policy_is_seeded_and_varies_across_participants() -> None:
    text = (PROTOCOLS / "exp2.yaml").read_text().replace("order: {policy: latin_square}", "order: {policy: random}")
    p = parse_protocol(text, "p.yaml")
    orders = [tuple(draw_order(p, f"P{k:02d}")) for k in range(1, 25)]
    assert orders == [tuple(draw_order(p, f"P{k:02d}")) for k in range(1, 25)]
    assert len(set(orders)) > 8
    assert all(sorted(o) == ["a", "b", "c", "d"] for o in orders)


def test_draws_are_independent_streams() -> None:
    """Changing the questionnaires leaves order, first targets and directions unchanged."""
    p = load_protocol(PROTOCOLS / "exp2.yaml")
    text = p.text.replace("questionnaires: [godspeed_v, comfort_continuum]", "questionnaires: [comfort_continuum]")
    q = parse_protocol(text, "p.yaml")
    for pid in ("P01", "P02", "P11"):
        d1, d2 = draw(p, pid), draw(q, pid)
        assert d1.order == d2.order
        assert [(c.first_target, c.direction, c.task_seed) for c in d1.conditions] == [
            (c.first_target, c.direction, c.task_seed) for c in d2.conditions
        ]


def test_questionnaire_draws_follow_the_instrument_flags() -> None:
    p = load_protocol(PROTOCOLS / "exp2.yaml")
    orders = set()
    for k in range(1, 9):
        for c in draw(p, f"P{k:02d}").conditions:
            gs, cc = c.questionnaires
            assert gs.instrument == "godspeed_v" and sorted(gs.item_order) == sorted(
                ["anxious_relaxed", "agitated_calm", "quiescent_surprised"]
            )
            assert gs.flipped == [False, False, False]  # pole_side: false in godspeed_v.yaml
            assert cc.item_order == ["comfort"]
            orders.add(tuple(gs.item_order))
    assert len(orders) == 6  # item_order: true -> all 3! orders occur over 32 administrations


def test_fixed_first_target_and_direction_are_respected() -> None:
    text = (PROTOCOLS / "exp2.yaml").read_text()
    text = text.replace("first_target: random", "first_target: 3").replace("direction: random", "direction: cw")
    p = parse_protocol(text, "p.yaml")
    assert isinstance(p, TargetsProtocol)
    d = draw(p, "P04")
    assert {(c.first_target, c.direction, c.direction_sign) for c in d.conditions} == {(3, "cw", -1)}


def test_draws_roundtrip_through_dict() -> None:
    from experiment.protocol.ordering import Draws

    d = draw(load_protocol(PROTOCOLS / "exp2.yaml"), "P03")
    assert Draws.from_dict(d.to_dict()) == d

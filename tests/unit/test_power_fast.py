"""analysis.power_fast (phri power's vectorised fast path) is the fast path of experiment.protocol.fastpath, and
phri power's per-study statistics are `phri analyze`'s on the simulated studies."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis import power_fast as pf
from analysis.exp2 import analyze_study
from analysis.load import Study
from analysis.power import pair_labels
from analysis.power_sim import Population, simulate_chunk, study_measures
from analysis.scoring import add_scores, measure_names
from experiment.humans.population import draw_participant
from experiment.protocol import fastpath as fp
from experiment.protocol.instruments import load_instrument
from experiment.protocol.loader import load_protocol
from tests.paths import PROTOCOLS

PROTOCOL = PROTOCOLS / "exp2.yaml"
CIDS = ["a", "b", "c", "d"]


def summary(force: float, hits: int, misses: int) -> dict:
    return {"resist_force_N": force, "hits": hits, "misses": misses, "peak_force_N": force + 1.0}


def cache() -> fp.SummaryCache:
    """Closed-loop summaries spanning the population curves: below, between and beyond the anchor forces, with
    and without missed targets, one condition with no target reached at all, one participant who faulted."""
    rows = {}
    forces = [(3.0, 9.0, 18.0, 60.0), (6.25, 12.5, 25.0, 250.0), (7.1, 14.9, 31.0, 48.0), (5.0, 12.0, 40.0, 120.0)]
    for i, fs in enumerate(forces):
        exp = {c: summary(f, 8 - (i + j) % 3, (i + j) % 3) for j, (c, f) in enumerate(zip(CIDS, fs, strict=True))}
        if i == 3:
            exp["d"] = summary(120.0, 0, 0)
        rows[f"P{i + 1:02d}"] = {"participant": f"P{i + 1:02d}", "status": "completed", "experience": exp}
    rows["P05"] = {"participant": "P05", "status": "faulted", "experience": {"a": summary(9.0, 8, 0)}}
    return fp.SummaryCache("0" * 64, str(PROTOCOL), [], 900001, rows, "exp2")


def protocol(missing_item: float, missing_comfort: float):
    proto = load_protocol(PROTOCOL)
    proto.simulated_participant = {
        **proto.simulated_participant,
        "missing_item_prob": missing_item,
        "missing_comfort_prob": missing_comfort,
    }
    return proto


def instruments(proto) -> dict:
    return {qid: load_instrument(qid) for qid in proto.questionnaires(CIDS[0])}


@pytest.mark.parametrize("missing", [(0.0, 0.033), (0.15, 0.3)])
def test_vectorised_ratings_equal_simulate_ratings_given_the_same_streams(missing: tuple[float, float]) -> None:
    c = cache()
    proto = protocol(*missing)
    ids = [f"P{k:03d}" for k in range(1, 61)]
    seed = 4242
    slow = fp.simulate_ratings(c, "paper", seed, ids, proto)
    draws = pf.participant_draws(seed, ids, CIDS, "paper", len(c.usable))
    params = pf.parameters(draws.z_params, "paper", {})
    from experiment.humans.responses import simulated_participant

    _p, cfg = simulated_participant(proto.simulated_participant, seed, "P01", population="paper")
    table = pf.experience_table(c.usable, CIDS, "test cache")
    fast = pf.ratings(table, draws, params, cfg)
    insts = instruments(proto)
    pf.check_items(insts, "exp2.yaml")
    for item, arr in fast.items():
        want = slow.pivot(index="participant", columns="condition", values=item).reindex(index=ids, columns=CIDS)
        np.testing.assert_array_equal(arr[0], want.to_numpy(dtype=float), err_msg=item)
    assert np.isnan(fast["comfort"]).any() and np.isfinite(fast["comfort"]).mean() > 0.5
    if missing[0] > 0:
        assert np.isnan(fast["agitated_calm"]).any()
    scored = add_scores(slow, insts)
    measures = pf.scores(fast, insts)
    assert list(measures) == measure_names(insts)
    for m, arr in measures.items():
        want = scored.pivot(index="participant", columns="condition", values=m).reindex(index=ids, columns=CIDS)
        np.testing.assert_allclose(arr[0], want.to_numpy(dtype=float), rtol=1e-12, atol=0, err_msg=m)


def test_parameters_are_draw_participants_and_fixed_values_apply_to_everyone() -> None:
    ids = ["P01", "P02", "P17", "X9"]
    draws = pf.participant_draws(3, ids, CIDS, "paper", 4)
    got = pf.parameters(draws.z_params[0], "paper", {"comfort_noise": 12.0, "strength_N": 30.0})
    for j, pid in enumerate(ids):
        want = draw_participant(3, pid, {"comfort_noise": 12.0}).as_dict()
        for name in pf.distributions("paper"):
            assert got[name][j] == want[name], (pid, name)
    assert "strength_N" not in got  # a motor parameter does not enter the answers


def test_study_draws_are_per_study_and_nested_in_n() -> None:
    seeds = [11, 12, 13]
    big = pf.study_draws(seeds, 20, 7, 4, 9)
    small = pf.study_draws(seeds[1:], 8, 7, 4, 9)  # other studies drawn with it, fewer participants
    for field in ("pick", "z_params", "normals", "uniforms"):
        np.testing.assert_array_equal(getattr(big, field)[1:, :8], getattr(small, field), err_msg=field)
    assert big.pick.max() < 7 and big.normals.shape == (3, 20, 4, pf.NORMALS)
    assert not np.array_equal(big.normals[0], big.normals[1])


def test_power_statistics_are_phri_analyzes_on_simulated_studies() -> None:
    """A few simulated studies of phri power, each analysed by `phri analyze`'s analyze_study (score, RM-ANOVA
    with per-measure listwise deletion and Greenhouse-Geisser, the planned paired contrasts with Holm): the
    vectorised statistics phri power counts are the same numbers to 1e-9."""
    c = cache()
    pop = Population("paper", "paper", {"missing_item_prob": 0.05, "missing_comfort_prob": 0.1})
    studies, n_max, ns = [0, 5], 14, [6, 14]
    res = simulate_chunk(str(PROTOCOL), [], c, pop, 9, studies, n_max, ns)
    arrays = study_measures(str(PROTOCOL), [], c, pop, 9, studies, n_max)
    proto = load_protocol(PROTOCOL)
    insts = instruments(proto)
    items = [it.id for inst in insts.values() for it in inst.items]
    ids = [f"P{k:02d}" for k in range(1, n_max + 1)]
    checked = 0
    for i, s in ((0, 0), (0, 1), (1, 0)):  # (index of n, index of study): three analyze_study runs (~1 s each)
        n = ns[i]
        rows = [
            {"participant": ids[p], "condition": cid, "position": j + 1} | {it: arrays[it][s, p, j] for it in items}
            for p in range(n)
            for j, cid in enumerate(CIDS)
        ]
        ratings = pd.DataFrame(rows)
        ratings["condition"] = pd.Categorical(ratings["condition"], categories=CIDS, ordered=True)
        study = Study("exp2", ratings, [{"id": cid} for cid in CIDS], items, insts, pilot=True)
        out = analyze_study(study)
        for m in measure_names(insts):
            r = {k: v[i, s] for k, v in res[m].items()}
            om = out["omnibus"][out["omnibus"]["measure"] == m]
            if om.empty:
                assert np.isnan(r["p"])
                continue
            o = om.iloc[0]
            assert r["n"] == o["n"]
            np.testing.assert_allclose(
                [r["F"], r["p"], r["eps_gg"], r["p_gg"]], [o["F"], o["p"], o["eps_gg"], o["p_gg"]], rtol=1e-9
            )
            t2 = out["table2"][out["table2"]["measure"] == m]
            assert list(t2["contrast"]) == pair_labels(CIDS)
            np.testing.assert_allclose(r["F_pairs"], t2["F"], rtol=1e-9)
            np.testing.assert_allclose(r["p_pairs"], t2["p"], rtol=1e-9, atol=1e-15)
            np.testing.assert_allclose(r["p_holm"], t2["p_holm"], rtol=1e-9, atol=1e-15)
            checked += 1
    assert checked >= 12
    # listwise deletion happened: some study lost participants on comfort
    assert (res["comfort"]["n"][1] < n_max).any()

"""Fast-path power against full closed-loop pilots on a small grid.

Eight participants run the whole closed loop (`phri pilot`, seed 7). phri power's fast path
(`analysis.power_fast`, fed the pilot participants' own streams by `participant_draws`: same response parameters,
same response noise) gives the same eight experiences resampled from a cache of eight *other* closed-loop
participants, which is what `phri power` does for every simulated participant. Every subset of n of them
(n = 4, 5, 6) is a study; the power of each measure and contrast from the pilots' ratings and from the fast
path's must agree on average within a bound: the only difference is whose closed loop each participant's
experience came from. (Single cells are not bounded: with 8 participants the
subsets of a size overlap so much that one participant's experience can flip a weak contrast in all of them; a
run at n = 5, 6, 7 gave a mean |difference| of 0.034 with one such cell, comfort (c)-(d) at n = 7, 1.0 vs 0.0.)
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pandas as pd
import pytest

from analysis import power_fast as pf
from analysis.load import load_sessions
from analysis.power import pair_labels, study_stats
from analysis.scoring import add_scores, measure_names
from experiment.cli import main
from experiment.protocol import fastpath as fp
from experiment.protocol.cmd_pilot import participant_ids
from tests.phri_cli import short_protocol

pytestmark = pytest.mark.slow  # every test here takes > ~5 s (or shares a fixture that does)

M = 8
NS = (4, 5, 6)
ALPHA = 0.05
MEAN_BOUND = 0.08  # largest allowed mean over all measure x contrast x n cells of |power(pilot) - power(fast)|


def pilot_measures(ratings: pd.DataFrame, study) -> dict[str, np.ndarray]:
    """Scored pilot ratings: measure -> participants x conditions."""
    scored = add_scores(ratings, study.instruments)
    ids = participant_ids(M)
    return {
        m: scored.pivot(index="participant", columns="condition", values=m)
        .reindex(index=ids, columns=study.condition_ids)
        .to_numpy(dtype=float)
        for m in measure_names(study.instruments)
    }


def fast_measures(cache: fp.SummaryCache, proto_path, study) -> dict[str, np.ndarray]:
    """phri power's vectorised fast path for the pilot's participants (their own streams, seed 7)."""
    from experiment.humans.responses import simulated_participant
    from experiment.protocol.loader import load_protocol

    proto = load_protocol(proto_path)
    cids = study.condition_ids
    draws = pf.participant_draws(7, participant_ids(M), cids, "paper", len(cache.usable))
    _p, cfg = simulated_participant(proto.simulated_participant, 7, "P01", population="paper")
    table = pf.experience_table(cache.usable, cids, "cache")
    items = pf.ratings(table, draws, pf.parameters(draws.z_params, "paper", {}), cfg)
    return {m: a[0] for m, a in pf.scores(items, study.instruments).items()}


def powers(measures: dict[str, np.ndarray], cids: list[str]) -> dict[tuple[str, str, int], float]:
    out = {}
    for m, Y in measures.items():
        for n in NS:
            subsets = np.array(list(combinations(range(len(Y)), n)))
            r = study_stats(Y[subsets])
            for j, lab in enumerate(pair_labels(cids)):
                out[(m, lab, n)] = float(np.mean(r["p_pairs"][:, j] < ALPHA))
            out[(m, "omnibus", n)] = float(np.mean(r["p"] < ALPHA))
    return out


@pytest.fixture(scope="module")
def both(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, dict]:
    tmp = tmp_path_factory.mktemp("closed_loop_power")
    proto = short_protocol(tmp, name="exp2_tiny.yaml")
    data = tmp / "pilot"
    assert main(["pilot", str(proto), "--participants", str(M), "--seed", "7", "--data", str(data), "--jobs", "2"]) == 0
    study = load_sessions(data, include_pilot=True)
    ids = participant_ids(M)
    cache = fp.build_cache(proto, n=M, folder=tmp / "cache")  # other participants (the cache's own seed)
    assert cache.seed != 7 and len(cache.usable) >= M - 1
    assert list(study.ratings["participant"].unique()) == ids
    cids = study.condition_ids
    return powers(pilot_measures(study.ratings, study), cids), powers(fast_measures(cache, proto, study), cids)


def test_fast_path_power_is_close_to_closed_loop_power(both: tuple[dict, dict]) -> None:
    pilot, fast = both
    assert pilot.keys() == fast.keys() and len(pilot) == 5 * 7 * len(NS)
    diff = np.array([abs(pilot[k] - fast[k]) for k in pilot])
    worst = max(pilot, key=lambda k: abs(pilot[k] - fast[k]))
    print(f"mean |diff| {diff.mean():.3f}, max {diff.max():.3f} at {worst}: {pilot[worst]:.2f} vs {fast[worst]:.2f}")
    assert diff.mean() <= MEAN_BOUND
    # not trivially equal at zero power: the strong contrast is detected in both
    assert pilot[("comfort", "a-d", 6)] > 0.5 and fast[("comfort", "a-d", 6)] > 0.5

"""The ratings fast path (experiment.protocol.fastpath) against full closed-loop pilots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.load import load_sessions
from analysis.power_sim import simulate_study
from experiment.cli import main
from experiment.errors import UserError
from experiment.protocol import fastpath as fp
from tests.phri_cli import short_protocol

pytestmark = pytest.mark.slow  # every test here takes > ~5 s (or shares a fixture that does)


@pytest.fixture(scope="module")
def pilot_and_cache(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, fp.SummaryCache, Path]:
    tmp = tmp_path_factory.mktemp("fastpath")
    proto = short_protocol(tmp, n_targets=3, timeout_s=2.0, name="exp2_small.yaml")
    data = tmp / "pilot"
    assert main(["pilot", str(proto), "--participants", "2", "--seed", "7", "--data", str(data)]) == 0
    cache = fp.build_cache(proto, n=2, seed=7, folder=tmp / "cache")
    return proto, data, cache, tmp / "cache"


def test_fast_path_reproduces_the_closed_loop_pilot_ratings(pilot_and_cache) -> None:
    proto, data, cache, _folder = pilot_and_cache
    pilot = load_sessions(data, include_pilot=True).ratings
    fast = fp.simulate_ratings(cache, "paper", 7, ["P01", "P02"])
    assert list(fast.columns) == list(pilot.columns)
    pd.testing.assert_frame_equal(fast, pilot, check_dtype=False)
    study = simulate_study(cache, "paper", 7, ["P01", "P02"])
    assert study.condition_ids == ["a", "b", "c", "d"] and study.pilot


def test_cache_is_reused_and_keyed_by_protocol_and_overrides(pilot_and_cache) -> None:
    proto, _data, cache, folder = pilot_and_cache

    def refuse(*_a, **_k):
        raise AssertionError("the cache should not run anything")

    again = fp.build_cache(proto, n=2, seed=7, folder=folder, map_fn=refuse)
    assert again.rows == cache.rows
    files = list(folder.glob("*.json"))
    assert len(files) == 1 and files[0].name == f"{cache.key}-s7.json"
    assert json.loads(files[0].read_text())["format"] == fp.FORMAT
    assert fp.cache_key(proto, ["controller.mpc.lam=0.7"]) != cache.key
    with pytest.raises(UserError, match="only controller"):
        fp.cache_key(proto, ["limits.force_N=3"])


def test_other_participants_resample_whole_cached_participants(pilot_and_cache) -> None:
    _proto, _data, cache, _folder = pilot_and_cache
    ids = [f"P{k:03d}" for k in range(1, 41)]
    a = fp.simulate_ratings(cache, "paper", 123, ids)
    b = fp.simulate_ratings(cache, "paper", 123, ids)
    pd.testing.assert_frame_equal(a, b)  # deterministic
    assert len(a) == 40 * 4 and set(a["condition"]) == {"a", "b", "c", "d"}
    assert a.groupby("participant")["position"].apply(lambda s: sorted(s.dropna()) == [1, 2, 3, 4]).all()
    # the response model still separates the conditions from the cached experience (robot force rises a -> d)
    m = a.groupby("condition", observed=True)["comfort"].mean()
    assert m["a"] > m["d"]
    assert np.isfinite(a["anxious_relaxed"]).mean() > 0.9

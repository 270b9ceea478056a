"""`phri power`: the vectorised analysis equals `phri analyze`'s, the CLI writes its tables, serial == Dask."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pingouin as pg
import pytest

from analysis.power import holm, needed_n, pair_labels, power_table, study_stats
from analysis.power_sim import load_population, parse_n_grid, study_seed
from analysis.rm_anova import planned_comparisons, rm_anova
from experiment.errors import UserError
from tests.phri_cli import phri, short_protocol

pytestmark = pytest.mark.slow  # every test here takes > ~5 s (or shares a fixture that does)

CIDS = ["a", "b", "c", "d"]


def random_studies(rng: np.random.Generator, S: int, n: int, likert: bool) -> np.ndarray:
    """Studies x participants x conditions of rating-like values with effects, ties and missing cells."""
    effect = np.array([0.6, 0.3, -0.2, -0.9]) * (1.0 if likert else 60.0)
    person = rng.normal(0, 0.5 if likert else 20.0, size=(S, n, 1))
    noise = rng.normal(0, 0.7 if likert else 25.0, size=(S, n, 4))
    Y = (3.0 if likert else 0.0) + effect + person + noise
    Y = np.clip(np.round(Y), 1, 5) if likert else np.clip(np.round(Y), -100, 100)
    Y[rng.random((S, n, 4)) < 0.04] = np.nan
    return Y


def analysis_of(Y: np.ndarray) -> tuple[dict | None, pd.DataFrame | None]:
    """analysis.rm_anova on one study (n x k); None where `phri analyze` refuses it."""
    long = pd.DataFrame(
        [
            {"participant": f"P{i + 1:02d}", "condition": c, "v": Y[i, j]}
            for i in range(Y.shape[0])
            for j, c in enumerate(CIDS)
        ]
    )
    try:
        omni = rm_anova(long, "v", "condition", "participant", order=CIDS).iloc[0].to_dict()
    except UserError:
        omni = None
    try:
        pairs = planned_comparisons(long, "v", "condition", "participant", order=CIDS)
    except UserError:
        pairs = None
    return omni, pairs


@pytest.mark.parametrize("likert", [True, False])
def test_study_stats_equal_the_analysis_on_random_studies(likert: bool) -> None:
    rng = np.random.default_rng(5 if likert else 6)
    Y = random_studies(rng, 40, 7, likert)
    Y[0, :4] = np.nan  # 3 complete participants for 4 conditions: the omnibus test is refused
    Y[1] = np.nan
    Y[1, :3] = [[2, 3, 4, 5], [3, 4, 5, 6], [1, 2, 3, 4]]  # constant differences: every t is undefined
    r = study_stats(Y)
    checked = refused = 0
    for s in range(len(Y)):
        omni, pairs = analysis_of(Y[s])
        if omni is None:
            assert np.isnan(r["F"][s]) and np.isnan(r["p"][s]) and np.isnan(r["p_gg"][s])
            refused += 1
        else:
            assert r["n"][s] == omni["n"]
            np.testing.assert_allclose(
                [r["F"][s], r["p"][s], r["eps_gg"][s], r["p_gg"][s]],
                [omni["F"], omni["p"], omni["eps_gg"], omni["p_gg"]],
                rtol=1e-9,
                atol=1e-12,
            )
            checked += 1
        if pairs is None:
            assert np.isnan(r["p_pairs"][s]).all()
        else:
            assert list(pairs["contrast"]) == pair_labels(CIDS)
            np.testing.assert_allclose(r["t"][s], pairs["t"], rtol=1e-9)
            np.testing.assert_allclose(r["F_pairs"][s], pairs["F"], rtol=1e-9)
            np.testing.assert_allclose(r["p_pairs"][s], pairs["p"], rtol=1e-9, atol=1e-15)
            np.testing.assert_allclose(r["p_holm"][s], pairs["p_holm"], rtol=1e-9, atol=1e-15)
    assert checked >= 30 and refused >= 2


def test_holm_equals_pingouin_and_treats_undefined_as_not_significant() -> None:
    rng = np.random.default_rng(1)
    p = rng.random((50, 6)) ** 3
    for row, adj in zip(p, holm(p), strict=True):
        np.testing.assert_allclose(adj, pg.multicomp(row, method="holm")[1], rtol=1e-12)
    q = holm(np.array([[0.001, np.nan, 0.02]]))
    np.testing.assert_allclose(q, [[0.003, 1.0, 0.04]])


def test_power_and_needed_n_from_per_study_p_values() -> None:
    ns = [8, 12]
    S, P = 10, 6
    p_pairs = np.full((2, S, P), 0.5)
    p_pairs[0, :9, 0] = 0.001  # a-b: 90 % at n = 8
    p_pairs[1, :, 1] = 0.03  # a-c: 100 % uncorrected at n = 12, 0 % after Holm (0.18) and Bonferroni
    res = {
        "comfort": {
            "F": np.full((2, S), 3.0),
            "p": np.full((2, S), 0.01),
            "p_gg": np.full((2, S), 0.2),
            "F_pairs": np.full((2, S, P), 4.0),
            "p_pairs": p_pairs,
            "p_holm": holm(p_pairs),
            "p_bonferroni": np.minimum(1, p_pairs * P),
        }
    }
    pw = power_table(res, ns, CIDS, 0.05)
    ab = pw[(pw.contrast == "a-b")].set_index("n")
    assert ab.loc[8, "power"] == 0.9 and ab.loc[8, "power_holm"] == 0.9 and ab.loc[12, "power"] == 0.0
    ac = pw[(pw.contrast == "a-c")].set_index("n")
    assert ac.loc[12, "power"] == 1.0 and ac.loc[12, "power_holm"] == 0.0 and ac.loc[12, "power_bonferroni"] == 0.0
    assert set(pw[pw.contrast == "omnibus"]["power"]) == {1.0} and set(pw[pw.contrast == "omnibus_gg"]["power"]) == {
        0.0
    }
    nn = needed_n(pw).set_index(["contrast", "correction"])
    assert nn.loc[("a-b", "holm"), "n_80"] == 8 and nn.loc[("a-b", "holm"), "n_90"] == 8
    assert nn.loc[("a-c", "none"), "n_90"] == 12 and pd.isna(nn.loc[("a-c", "holm"), "n_80"])
    assert nn.loc[("omnibus", "none"), "n_80"] == 8


def test_n_grid_population_file_and_study_seeds(tmp_path: Path) -> None:
    assert parse_n_grid("8:40:4") == list(range(8, 41, 4)) and parse_n_grid("10,14") == [10, 14]
    for bad in ("8:40", "40:8:4", "2:6:2", "x", "8,8"):
        with pytest.raises(UserError, match="--n"):
            parse_n_grid(bad)
    assert load_population("paper").base == "paper"
    f = tmp_path / "pop.yaml"
    f.write_text("format: phri-population/1\nbase: paper\nmissing: {missing_comfort_prob: 0.125}\n")
    assert load_population(str(f)).settings == {"missing_comfort_prob": 0.125}
    for text, field in (
        ("format: phri-population/1\nmissing: {missing_comfort_prob: 1.5}\n", "missing.missing_comfort_prob"),
        ("format: phri-population/1\nparameters: {strength_N: 30}\n", "parameters.strength_N: a motor parameter"),
        ("format: phri-population/1\nparameters: {comfort_nois: 3}\n", "parameters.comfort_nois: unknown"),
        ("format: phri-population/2\n", "format"),
        ("format: phri-population/1\nbase: nobody\n", "base"),
    ):
        f.write_text(text)
        with pytest.raises(UserError, match=field):
            load_population(str(f))
    seeds = {study_seed(1, s) for s in range(1000)}
    assert len(seeds) == 1000 and study_seed(1, 3) == study_seed(1, 3) != study_seed(2, 3)


@pytest.fixture(scope="module")
def power_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path, subprocess.CompletedProcess]:
    tmp = tmp_path_factory.mktemp("power")
    proto = short_protocol(tmp, name="exp2_tiny.yaml")
    common = ["--n", "6:10:2", "--sims", "60", "--cache-participants", "3", "--cache", str(tmp / "cache")]
    serial = phri("power", str(proto), *common, "--out", str(tmp / "serial"))
    assert serial.returncode == 0, serial.stderr
    par = phri("power", str(proto), *common, "--jobs", "2", "--out", str(tmp / "jobs2"))
    assert par.returncode == 0, par.stderr
    return proto, tmp / "serial", tmp / "jobs2", serial


def test_power_cli_writes_the_tables_and_the_figure(power_runs) -> None:
    _proto, out, _par, r = power_runs
    for name in ("power.csv", "power.json", "needed_n.csv", "power.png", "power.pdf"):
        assert (out / name).stat().st_size > 0
    pw = pd.read_csv(out / "power.csv")
    assert list(pw.columns) == ["measure", "contrast", "n", "power", "power_holm", "power_bonferroni", "median_F"]
    measures = ["anxious_relaxed", "agitated_calm", "quiescent_surprised", "perceived_safety", "comfort"]
    assert list(dict.fromkeys(pw.measure)) == measures
    assert set(pw.contrast) == {*pair_labels(CIDS), "omnibus", "omnibus_gg"} and sorted(set(pw.n)) == [6, 8, 10]
    pairs = pw[~pw.contrast.str.startswith("omnibus")]
    assert (pairs.power_holm <= pairs.power + 1e-12).all() and (
        pairs.power_bonferroni <= pairs.power_holm + 1e-12
    ).all()
    # the response model separates the weakest and the strongest robot: comfort (a)-(d) is detected at n = 10
    assert pw.set_index(["measure", "contrast", "n"]).loc[("comfort", "a-d", 10), "power"] > 0.8
    doc = json.loads((out / "power.json").read_text())
    assert doc["sims"] == 60 and doc["n"] == [6, 8, 10] and doc["cache"]["closed_loop_participants"] == 3
    assert Path(doc["cache"]["file"]).exists() and len(doc["power"]) == len(pw)
    nn = pd.read_csv(out / "needed_n.csv")
    assert list(nn.columns) == ["measure", "contrast", "correction", "n_80", "n_90"]
    assert "n(80%)" in r.stdout and "comfort" in r.stdout


def test_power_with_dask_equals_serial(power_runs) -> None:
    _proto, serial, par, _r = power_runs
    pd.testing.assert_frame_equal(pd.read_csv(serial / "power.csv"), pd.read_csv(par / "power.csv"))
    pd.testing.assert_frame_equal(pd.read_csv(serial / "needed_n.csv"), pd.read_csv(par / "needed_n.csv"))


def test_power_refuses_bad_arguments_and_existing_outputs(power_runs) -> None:
    proto, out, _par, _r = power_runs
    for args, needle in (
        (["--n", "8:4:2"], "--n"),
        (["--alpha", "1.5"], "--alpha"),
        (["--sims", "0"], "--sims"),
        (["--population", "nobody"], "--population"),
        (["--set", "limits.force_N=3"], "only controller"),
    ):
        r = phri("power", str(proto), *args, "--cache-participants", "3", "--out", str(out.parent / "bad"))
        assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    before = (out / "power.csv").read_bytes()
    r = phri("power", str(proto), "--out", str(out))
    assert r.returncode == 2 and "already exists" in r.stderr
    assert (out / "power.csv").read_bytes() == before


def test_a_larger_cache_file_gives_exactly_the_participants_asked_for(power_runs) -> None:
    """The cache file of ``power_runs`` holds 3 closed-loop participants; asking for 2 uses P01, P02 only (and runs
    nothing), so a command's result does not depend on how large the cache grew before."""
    from experiment.protocol.fastpath import build_cache

    proto, out, _par, _r = power_runs

    def must_not_run(*_columns):
        raise AssertionError("the cache already holds P01, P02")

    cache = build_cache(proto, n=2, folder=out.parent / "cache", map_fn=must_not_run)
    assert list(cache.rows) == ["P01", "P02"]
    assert len(build_cache(proto, n=3, folder=out.parent / "cache", map_fn=must_not_run).rows) == 3

"""`phri simulate` on the Sec. IV scenarios: files written, metrics, and the paper's claims where they hold."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from experiment.cli import main
from experiment.control.simulate import load_scenario, simulate
from tests.paths import PROTOCOLS

SIMS = PROTOCOLS / "simulations"


def metrics_of(name: str) -> dict:
    return simulate(load_scenario(SIMS / f"{name}.yaml"))[1]


@pytest.mark.slow
def test_every_scenario_runs_and_writes_csv_json_png(tmp_path):
    files = sorted(SIMS.glob("*.yaml"))
    assert len(files) >= 8
    assert main(["simulate", *map(str, files), "--out", str(tmp_path)]) == 0
    for f in files:
        name = load_scenario(f)["name"]
        df = pd.read_csv(tmp_path / f"{name}.csv")
        assert {"t", "r", "p", "v", "u", "du", "f_h"} <= set(df.columns)
        m = json.loads((tmp_path / f"{name}.json").read_text())
        for key in ("peak_abs_u", "steps_u_at_bound", "min_p", "max_p", "final_p", "settling_time_s",
                    "max_input_bound_violation", "max_slack"):  # fmt: skip
            assert key in m
        assert m["max_input_bound_violation"] <= 1e-9 and m["max_du_bound_violation"] <= 1e-9
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000


def test_table_i_as_printed_cannot_reach_a_5_m_step():
    m = metrics_of("fig5")  # K = 10 N/m, |u| <= 10 N: the static limit is |p| <= u_max / K = 1 m
    assert m["final_p"] == pytest.approx(1.0, abs=0.01)
    assert m["peak_abs_u"] == pytest.approx(10.0)


def test_reading_reproduces_fig5_and_fig6():
    f5, f6 = metrics_of("fig5_reading"), metrics_of("fig6_reading")
    assert f5["final_p"] == pytest.approx(5.0, abs=0.02) and f6["final_p"] == pytest.approx(5.0, abs=0.02)
    assert f6["steps_u_at_bound"] == 16  # the paper's 12 steps are met by fig6_r04, not by this reading
    assert f6["peak_abs_u"] == pytest.approx(5.0)
    assert f6["settling_time_s"] > f5["settling_time_s"]  # tighter force bound, slower settling


def test_table_i_intact_with_a_0p4_m_step_gives_fig6s_12_steps():
    f5, f6 = metrics_of("fig5_r04"), metrics_of("fig6_r04")
    assert f6["steps_u_at_bound"] == 12  # the paper: "active for 12 steps (1.2 s)"
    assert f5["steps_u_at_bound"] == 0 and f6["peak_abs_u"] == pytest.approx(5.0)
    assert f5["final_p"] == pytest.approx(0.4, abs=0.005) and f6["final_p"] == pytest.approx(0.4, abs=0.005)
    assert f6["rise_time_s"] > f5["rise_time_s"]  # the tighter bound slows the approach to the reference


def test_human_force_estimate_is_the_previous_steps_by_default():
    sc = load_scenario(SIMS / "fig5_r04.yaml")
    prev, cur = simulate(sc)[0], simulate(sc, "current")[0]
    assert simulate(sc)[1]["human_estimate"] == "previous"
    # the push starts at t = 0: with the previous step's force the first solve does not know of it yet
    k = 0
    assert prev["u"].iloc[k] != pytest.approx(cur["u"].iloc[k])
    assert (prev["u"] - cur["u"]).abs().max() > 1e-3


def test_fig7_tuning_lowers_the_force_peak_and_reaches_the_bound():
    a, b = metrics_of("fig7a_reading"), metrics_of("fig7b_reading")
    assert b["peak_abs_u"] < a["peak_abs_u"]
    assert b["min_p"] == pytest.approx(-1.0, abs=0.02)


def test_bad_scenario_is_a_user_error(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nduration_s: 1\nreference: {type: step, to: 1}\ncontroller: {N: 5, Nc: 9}\n")
    assert main(["simulate", str(bad), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "Nc" in err and "Traceback" not in err

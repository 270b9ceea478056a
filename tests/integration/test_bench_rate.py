"""``phri bench rate``: the closed-loop evidence for the MPC period and force rate (docs/controller.md)."""

from __future__ import annotations

import math

from experiment.bench.mpc_rate import run_one


def test_a_tighter_force_rate_resists_a_push_later_and_the_force_limit_holds() -> None:
    """The 10 ms MPC against a 20 N push: 2 N per step builds the resisting force later than the experiments'
    20 N per step and lets the handle move further; at the identified 12.5 N limit the command never exceeds it."""
    slow, fast = run_one(10, 250.0, du_N=2.0), run_one(10, 250.0, du_N=20.0)
    assert not math.isnan(slow["t90_s"]) and not math.isnan(fast["t90_s"])
    assert slow["t90_s"] > fast["t90_s"] > 0.0
    assert slow["peak_disp_mm"] > fast["peak_disp_mm"]
    limited = run_one(10, 12.5)
    assert limited["du_N"] == 20.0  # None: the experiments' settings
    assert limited["peak_u_safe_N"] <= 12.5 + 1e-9
    assert limited["peak_disp_mm"] > 10 * fast["peak_disp_mm"]  # the limit, not the controller, lets it move


def test_the_paper_rate_of_one_ms_oscillates_to_the_force_limit_and_ten_ms_holds_the_centre() -> None:
    """Table I's N = 30 at 1 ms spans 30 ms, too short for the virtual dynamics: the command rings up to the 250 N
    limit; at the experiments' 10 ms the centre is held within a few mm."""
    one, ten = run_one(1, 250.0), run_one(10, 250.0)
    assert one["peak_u_safe_N"] >= 249.0 and one["peak_disp_mm"] > 50.0
    assert ten["peak_disp_mm"] < 5.0 and ten["peak_u_safe_N"] < 50.0

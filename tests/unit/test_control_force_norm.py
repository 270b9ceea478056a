"""The MPC force bound as a magnitude (`controller.force_bound: norm`, experiment.control.gpc.PlanarGPC) against the
per-axis bound, in the Exp 2 chain with a participant pushing diagonally (the case where they differ most)."""

from __future__ import annotations

import numpy as np
import pytest

from experiment.control.chain import EXPERIMENT_MPC, ChainConfig, ControlChain
from experiment.control.gpc import FALLBACK


def _chain(bound: str, **extra) -> ControlChain:  # noqa: ANN003
    mpc = {**EXPERIMENT_MPC, "q": 1e4, "y_min": -0.1, "y_max": 0.1}
    ch = ControlChain(ChainConfig.from_dict({"mpc": mpc, "force_bound": bound, **extra}), dt=0.001)
    ch.set_limits(force_N=6.25, velocity_mps=0.6)
    return ch


def _peak(ch: ControlChain, push: np.ndarray, ticks: int = 3000) -> float:
    """Peak |u_safe| (N) with the handle held 3 cm out along the push."""
    p, v, peak = 0.03 * push / np.hypot(*push), np.zeros(2), 0.0
    for _ in range(ticks):
        o = ch.step(p, v, push, np.zeros(2))
        peak = max(peak, float(np.hypot(*o.u_safe)))
    return peak


@pytest.mark.parametrize("angle_deg", [45.0, 30.0, 0.0])
def test_norm_bound_holds_the_magnitude_where_the_axis_bound_reaches_sqrt2(angle_deg: float) -> None:
    a = np.radians(angle_deg)
    push = 12.0 * np.array([np.cos(a), np.sin(a)])  # the participant pushes harder than the bound
    axis, norm = _peak(_chain("axis"), push), _peak(_chain("norm"), push)
    assert norm <= 6.25 + 1e-9  # |u| <= F for every MPC output
    if angle_deg == 45.0:
        assert axis == pytest.approx(6.25 * np.sqrt(2), rel=1e-3)  # 8.84 N: each axis at its own bound
        assert norm >= 6.25 * np.cos(np.pi / 16) - 1e-6
    if angle_deg == 0.0:
        assert axis == pytest.approx(norm, rel=1e-3)  # along an axis both bounds are the same


def test_norm_option_validated_and_falls_back_safely(monkeypatch) -> None:  # noqa: ANN001
    with pytest.raises(ValueError, match="force_bound must be axis or norm"):
        ChainConfig.from_dict({"force_bound": "circle"})
    with pytest.raises(ValueError, match="needs the daqp backend"):
        _chain("norm", mpc_axes=[{"backend": "osqp"}, {"backend": "osqp"}])
    ch = _chain("norm")
    _peak(ch, np.array([9.0, 9.0]), ticks=200)
    u0 = ch.out.u_safe.copy()

    def boom(*a, **k):  # noqa: ANN002, ANN003
        raise RuntimeError("solver down")

    monkeypatch.setattr(ch.planar, "_fill", boom)
    o = ch.step(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    assert o.solver == FALLBACK and "solver down" in o.event
    assert np.all(np.abs(o.u_safe) <= np.abs(u0) + 1e-12)  # decays toward zero force

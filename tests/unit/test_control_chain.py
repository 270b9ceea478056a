"""The control chain: multi-rate MPC, limits per condition, override, reset, exceptions never escape."""

from __future__ import annotations

import numpy as np
import pytest

from experiment.control.chain import ChainConfig, ControlChain
from experiment.control.gpc import FALLBACK, NOT_SOLVED
from experiment.devices.sim import SimDevice


class Push:
    """A human who pushes +force_N on x between t0 and t1 (s)."""

    def __init__(self, force_N: float, t0: float = 0.2, t1: float = 2.0) -> None:
        self.F, self.t0, self.t1 = force_N, t0, t1

    def force(self, t, p, v, out):
        out[0] = self.F if self.t0 <= t < self.t1 else 0.0
        out[1] = 0.0


def run(chain: ControlChain, human, seconds: float = 2.5):
    dev = SimDevice(human=human, seed=1)
    dev.open()
    dev.enable()
    r = np.zeros(2)
    rows = []
    for _ in range(int(seconds / chain.dt)):
        s = dev.read()
        o = chain.step(s.p, s.v, s.f, r)
        dev.command(*o.u_c)
        rows.append((s.t, s.p[0], o.u_safe[0], o.solver, o.p_d[0]))
    return np.array(rows)


def test_mpc_runs_at_its_own_rate_below_the_loop():
    chain = ControlChain(ChainConfig(), dt=0.001)
    assert chain.mpc_every == 10
    rows = run(chain, Push(5.0), seconds=0.1)
    solved = rows[:, 3] != NOT_SOLVED
    assert solved.sum() == 10 and np.all(np.nonzero(solved)[0] % 10 == 0)


@pytest.mark.parametrize("force", [6.25, 12.5, 25.0])
def test_force_limit_of_the_condition_bounds_u_safe_and_holds_the_centre_when_it_can(force):
    chain = ControlChain(ChainConfig(), dt=0.001)
    chain.set_limits(force_N=force)
    rows = run(chain, Push(15.0))
    assert np.abs(rows[:, 2]).max() <= force + 1e-9
    if force > 15.0:  # stronger than the human: the handle stays near the centre
        assert np.abs(rows[:, 1]).max() < 0.01
    else:  # weaker: the human moves the handle away
        assert rows[:, 1].max() > 0.02


def test_position_loop_tracks_the_admittance():
    chain = ControlChain(ChainConfig(), dt=0.001)
    chain.set_limits(force_N=6.25)
    rows = run(chain, Push(15.0))
    assert np.abs(rows[:, 1] - rows[:, 4]).max() < 2e-3  # |p - p_d| < 2 mm throughout


def test_override_replaces_mpc_and_reset_clears_state():
    # the admittance pulse drive integrates the override (the motor drive bypasses it: test_tasks / chain docs)
    chain = ControlChain(ChainConfig(pulse_drive="admittance"), dt=0.001)
    z = np.zeros(2)
    o = chain.step(z, z, z, z, u_override=np.array([4.0, -4.0]))
    assert list(o.u_safe) == [4.0, -4.0] and o.solver == NOT_SOLVED
    for _ in range(50):
        chain.step(z, z, z, z, u_override=np.array([4.0, -4.0]))
    assert abs(chain.admittance.p_d[0]) > 0
    chain.reset()
    assert not chain.out.u_safe.any() and not any(chain.admittance.p_d) and not any(chain.admittance.v_d)
    assert chain.tick == 0


def test_exception_in_a_stage_gives_zero_command_and_an_event(monkeypatch):
    chain = ControlChain(ChainConfig(), dt=0.001)
    z = np.zeros(2)
    chain.step(z, z, np.array([20.0, 0.0]), z)

    def boom(*a, **k):
        raise FloatingPointError("injected")

    monkeypatch.setattr(chain.position, "step", boom)
    o = chain.step(z, z, z, z)
    assert o.solver == FALLBACK and "injected" in o.event and not o.u_c.any()


def test_config_from_dict_validates_and_builds_per_axis_models():
    cfg = ChainConfig.from_dict(
        {"mpc": {"lam": 0.7}, "mpc_axes": [{}, {"model": {"M": 20.0, "D": 10.0, "K": 5.0}}], "estimator": "mutual"}
    )
    assert cfg.mpc.lam == 0.7 and cfg.axis_params(1).model.M == 20.0 and cfg.axis_params(0).model.M == 40.0
    with pytest.raises(ValueError, match="unknown controller key"):
        ChainConfig.from_dict({"mcp": {}})
    with pytest.raises(ValueError, match="integer multiple"):
        ControlChain(ChainConfig.from_dict({"mpc": {"dt": 0.0015}}), dt=0.001)


@pytest.mark.parametrize("force_bound", ["axis", "norm"])
def test_warm_up_leaves_no_trace_in_what_the_chain_computes(force_bound):
    """The RT process warms the chain up once before its first condition (the numerics' first-call set-up out of
    the ticks); the closed loop after it is bit-identical to one without it, on both QP layouts."""
    cold = ControlChain(ChainConfig(force_bound=force_bound), dt=0.001)
    warm = ControlChain(ChainConfig(force_bound=force_bound), dt=0.001)
    warm.warm_up()
    a, b = run(cold, Push(20.0), seconds=0.5), run(warm, Push(20.0), seconds=0.5)
    assert np.array_equal(a, b) and np.abs(a[:, 2]).max() > 1.0  # identical, and the MPC did push back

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


def run(chain: ControlChain, human, seconds: float = 2.5, after_tick=None):
    """The closed loop on the simulated device; ``after_tick(k, chain)`` runs after tick k's command."""
    dev = SimDevice(human=human, seed=1)
    dev.open()
    dev.enable()
    r = np.zeros(2)
    rows = []
    for k in range(int(seconds / chain.dt)):
        s = dev.read()
        o = chain.step(s.p, s.v, s.f, r)
        dev.command(*o.u_c)
        rows.append((s.t, s.p[0], o.u_safe[0], o.solver, o.p_d[0], o.u_safe[1]))
        if after_tick is not None:
            after_tick(k, chain)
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


class Sway:
    """A human who pushes 20 N around a circle (period 0.8 s): both axes' input bounds active at times."""

    def force(self, t, p, v, out):
        out[0], out[1] = 20.0 * np.cos(7.85 * t), 20.0 * np.sin(7.85 * t)


@pytest.mark.parametrize("force_bound", ["axis", "norm"])
def test_rehearsing_the_last_solve_leaves_no_trace_in_what_the_chain_computes(force_bound):
    """The MPC solver process solves the last QPs again just before a request is due (warm ahead). Rehearsed after
    every tick, resets and new limits among them, the closed loop is bit-identical to one never rehearsed: after a
    reset (an empty working set) there is nothing to rehearse, or the next solve would start elsewhere."""

    def events(k, c):
        if k % 700 == 350:
            c.reset()
        if k == 1000:
            c.set_limits(force_N=6.0)

    def rehearsed(k, c):
        events(k, c)
        c.rehearse()

    plain = ControlChain(ChainConfig(force_bound=force_bound), dt=0.001)
    again = ControlChain(ChainConfig(force_bound=force_bound), dt=0.001)
    a = run(plain, Sway(), seconds=2.0, after_tick=events)
    b = run(again, Sway(), seconds=2.0, after_tick=rehearsed)
    assert np.array_equal(a, b)
    assert np.abs(a[:, 2]).max() > 5.0 and np.abs(a[:, 5]).max() > 5.0  # the MPC worked on both axes


@pytest.mark.parametrize("force_bound", ["axis", "norm"])
def test_delayed_application_adds_the_same_increment_one_tick_later(force_bound):
    """``mpc_delay_ticks: 1``: the solve of tick k (from tick k's state) enters u_safe at tick k + 1, with its
    report; tick k itself keeps the held u_safe. Fed the same inputs, the first solve's increment is the one the
    immediate chain adds at tick k (nothing differs before it)."""
    now = ControlChain(ChainConfig(force_bound=force_bound), dt=0.001)
    late = ControlChain(ChainConfig(force_bound=force_bound, mpc_delay_ticks=1), dt=0.001)
    p, v, r = np.array([0.01, -0.02]), np.array([0.05, 0.0]), np.zeros(2)
    f = np.array([4.0, -3.0])
    a0 = now.step(p, v, f, r)  # tick 0: MPC tick
    u_now0, solver_now0 = a0.u_safe.copy(), a0.solver
    b0 = late.step(p, v, f, r)
    assert solver_now0 != NOT_SOLVED and np.abs(u_now0).max() > 0.5  # the immediate chain moved u_safe
    assert b0.solver == NOT_SOLVED and b0.solve_us == 0.0 and (b0.u_safe == 0.0).all()  # held in the solving tick
    b1 = late.step(p, v, f, r)  # tick 1: the increment of tick 0's solve, reported here
    assert b1.u_safe.tolist() == u_now0.tolist() and b1.solver == solver_now0 and b1.solve_us > 0.0
    b2 = late.step(p, v, f, r)
    assert b2.solver == NOT_SOLVED and b2.u_safe.tolist() == u_now0.tolist()  # applied once
    assert late.solves == now.solves == 1


def test_delayed_increment_is_dropped_by_an_override_and_by_a_reset():
    late = ControlChain(ChainConfig(mpc_delay_ticks=1), dt=0.001)
    p, v, f, r = np.zeros(2), np.zeros(2), np.array([5.0, 0.0]), np.zeros(2)
    late.step(p, v, f, r)  # solves, pending
    o = late.step(p, v, f, r, u_override=np.array([4.0, 0.0]))  # an Exp 1 pulse replaces u_safe
    assert o.u_safe.tolist() == [4.0, 0.0] and o.solver == NOT_SOLVED
    assert late.step(p, v, f, r).u_safe.tolist() == [4.0, 0.0]  # nothing pending any more
    late.reset()
    late.step(p, v, f, r)  # tick 0 after the reset: solves, pending
    late.reset()
    o = late.step(p, v, f, r)  # a new solve in tick 0, and no increment of the one before the reset
    assert o.solver == NOT_SOLVED and (o.u_safe == 0.0).all()


@pytest.mark.parametrize("bad", [2, -1, True, 0.5, "1"])
def test_delay_must_be_zero_or_one(bad):
    with pytest.raises(ValueError, match="mpc_delay_ticks must be 0 or 1"):
        ChainConfig.from_dict({"mpc_delay_ticks": bad})


def test_delayed_closed_loop_holds_the_push_like_the_immediate_one():
    """One tick (1 ms of a 10 ms MPC period) of delay changes the closed loop little: same force limit, the
    handle's excursion against a 15 N push within a millimetre of the immediate chain's."""
    out = {}
    for d in (0, 1):
        chain = ControlChain(ChainConfig(mpc_delay_ticks=d), dt=0.001)
        chain.set_limits(force_N=25.0)
        out[d] = run(chain, Push(15.0))
    assert np.abs(out[1][:, 2]).max() <= 25.0 + 1e-9
    assert abs(np.abs(out[1][:, 1]).max() - np.abs(out[0][:, 1]).max()) < 1e-3
    assert not np.array_equal(out[0][:, 2], out[1][:, 2])  # but it is a different controller

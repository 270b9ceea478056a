"""GPC-MPC: prediction matrices, constraint handling, soft feasibility, fallback, backends agree."""

from __future__ import annotations

from dataclasses import replace

import daqp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import cont2discrete

from experiment.control.chain import EXPERIMENT_MPC
from experiment.control.gpc import FALLBACK, SOLVED, SOLVED_CLIPPED, AxisGPC, GPCParams, prediction_matrices
from experiment.control.plant import AxisParams, AxisPlant, discretise

#: Table I's du limit (2 N per MPC step): the tests below check behaviour *at* the du limit
DU_2N = {"du_min": -2.0, "du_max": 2.0}


def rollout(P: GPCParams, p, v, u_prev, f_h, dU):
    """Brute force: simulate the plant with u_{k+j} = u_prev + sum(dU[:j+1]) (dU = 0 after Nc)."""
    plant = AxisPlant(P.model, P.dt, P.discretisation, x0=(p, v))
    u, out = u_prev, []
    for j in range(P.N):
        if j < P.Nc:
            u += dU[j]
        plant.step(u, f_h)
        out.append((plant.p, plant.v))
    return np.array(out)


@pytest.mark.parametrize("disc", ["euler", "zoh"])
@pytest.mark.parametrize("dt,N,Nc", [(0.1, 30, 20), (0.001, 30, 20), (0.01, 12, 12)])
def test_prediction_matches_brute_force_rollout(disc, dt, N, Nc):
    rng = np.random.default_rng(3)
    P = GPCParams(dt=dt, N=N, Nc=Nc, discretisation=disc, model=AxisParams(M=7.0, D=3.0, K=11.0))
    m = prediction_matrices(P)
    for _ in range(5):
        p, v, u_prev, f_h = rng.normal(size=4)
        dU = rng.normal(size=Nc)
        xi = np.array([p, v, u_prev])
        ref = rollout(P, p, v, u_prev, f_h, dU)
        np.testing.assert_allclose(m["Fp"] @ xi + m["hp"] * f_h + m["Phi_p"] @ dU, ref[:, 0], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(m["Fv"] @ xi + m["hv"] * f_h + m["Phi_v"] @ dU, ref[:, 1], rtol=1e-10, atol=1e-12)


def test_discretisations():
    prm = AxisParams(M=40, D=30, K=10)
    A, B = discretise(prm, 0.1, "euler")
    np.testing.assert_allclose(A, [[1, 0.1], [-10 / 40 * 0.1, 1 - 30 / 40 * 0.1]])  # paper Eq. 4
    np.testing.assert_allclose(B[:, 0], [0, 0.1 / 40])
    Az, Bz = discretise(prm, 0.1, "zoh")
    Ac, Bc = np.array([[0, 1], [-10 / 40, -30 / 40]]), np.array([[0], [1 / 40]])
    Ad, Bd, *_ = cont2discrete((Ac, Bc, np.eye(2), np.zeros((2, 1))), 0.1, method="zoh")
    np.testing.assert_allclose(Az, Ad, rtol=1e-12)
    np.testing.assert_allclose(Bz, Bd, rtol=1e-12)


def test_measurement_noise_is_zero_mean_with_configured_std():
    plant = AxisPlant(AxisParams(), 0.001, noise_std=1e-3, rng=np.random.default_rng(1))
    y = np.array([plant.measure() for _ in range(20000)])
    assert abs(y.mean()) < 3e-5
    assert y.std() == pytest.approx(1e-3, rel=0.03)


def test_params_validation_and_horizons_in_seconds():
    with pytest.raises(ValueError, match="Nc"):
        GPCParams(N=10, Nc=20)
    with pytest.raises(ValueError, match="u_min must be < u_max"):
        GPCParams(u_min=5, u_max=-5)
    P = GPCParams.from_dict({"dt": 0.01, "N_s": 0.3, "Nc_s": 0.2})
    assert (P.N, P.Nc) == (30, 20)
    d = P.describe()
    assert d["N_s"] == pytest.approx(0.3) and d["N"] == 30
    with pytest.raises(ValueError, match="unknown"):
        GPCParams.from_dict({"lambda_": 1})


def closed_loop(P: GPCParams, refs, pushes, steps=60):
    g = AxisGPC(P)
    plant = AxisPlant(P.model, P.dt)
    u, statuses, us, dus = 0.0, [], [], []
    for k in range(steps):
        r = float(refs[(k // 20) % len(refs)])
        fh = float(pushes[(k // 15) % len(pushes)])
        statuses.append(g.solve(plant.p, plant.v, u, fh, r))
        dus.append(g.du)
        u += g.du
        us.append(u)
        plant.step(u, fh)
    return np.array(statuses), np.array(us), np.array(dus), g


@settings(max_examples=25, deadline=None)
@given(
    refs=st.lists(st.floats(-0.3, 0.3), min_size=1, max_size=4),
    pushes=st.lists(st.floats(-40, 40), min_size=1, max_size=4),
    backend=st.sampled_from(["daqp", "osqp"]),
)
def test_hard_input_bounds_hold_exactly_under_random_references_and_pushes(refs, pushes, backend):
    P = GPCParams.from_dict({**EXPERIMENT_MPC, "backend": backend, "budget_us": 1e9})
    statuses, us, dus, g = closed_loop(P, refs, pushes)
    assert np.all(us <= P.u_max + 1e-9) and np.all(us >= P.u_min - 1e-9)
    assert np.all(dus <= P.du_max + 1e-9) and np.all(dus >= P.du_min - 1e-9)
    if backend == "daqp":  # OSQP may hit max_iter on this QP (docs/controller.md); its fallback keeps the bounds
        assert not np.any(statuses == FALLBACK), g.event


def test_soft_rows_keep_the_qp_feasible_where_hard_outputs_are_infeasible():
    # the human pushes 30 N against |u| <= 5 N: no admissible u keeps y <= 0.01 m over the horizon
    P = GPCParams.from_dict({**EXPERIMENT_MPC, **DU_2N, "u_min": -5, "u_max": 5, "y_min": -0.01, "y_max": 0.01})
    g = AxisGPC(P)
    st_ = g.solve(0.009, 0.2, 0.0, 30.0, 0.0)
    assert st_ in (SOLVED, SOLVED_CLIPPED)
    assert g.slack > 1e-4  # reported as a constraint violation
    assert g.du == pytest.approx(P.du_min)  # pushes back as hard as the du limit allows
    # the same QP with the slacks forced to zero (hard outputs) is infeasible
    ub = g.ub.copy()
    ub[P.Nc : g.n] = 0.0
    _x, _f, exitflag, _info = daqp.solve(g.H, g.f, g.A, ub, g.lb.copy())
    assert exitflag != 1


def test_fallback_on_exception_non_convergence_and_budget_then_recovers(monkeypatch):
    P = GPCParams.from_dict({**EXPERIMENT_MPC, **DU_2N})
    g = AxisGPC(P)

    def boom():
        raise RuntimeError("injected")

    monkeypatch.setattr(g, "solve_backend", boom)
    assert g.solve(0.0, 0.0, 3.0, 0.0, 0.0) == FALLBACK
    assert "injected" in g.event
    assert g.du == pytest.approx(-2.0)  # decays u = 3 N toward zero at the du limit
    assert g.solve(0.0, 0.0, 1.5, 0.0, 0.0) == FALLBACK and g.du == pytest.approx(-1.5)
    monkeypatch.undo()
    assert g.solve(0.0, 0.0, 0.0, 0.0, 0.01) in (SOLVED, SOLVED_CLIPPED) and g.event == ""

    slow = AxisGPC(replace(P, budget_us=0.0))
    assert slow.solve(0.0, 0.0, 0.0, 0.0, 0.01) == FALLBACK and "over budget" in slow.event

    stuck = AxisGPC(replace(P, backend="osqp", osqp={"max_iter": 1}, budget_us=1e9))
    assert stuck.solve(0.05, 0.3, 0.0, 20.0, 0.0) == FALLBACK and "converge" in stuck.event


def test_backends_agree_on_a_closed_loop_sequence():
    P = GPCParams.from_dict({**EXPERIMENT_MPC, "budget_us": 1e9})
    daqp_ = AxisGPC(P)
    osqp_ = AxisGPC(replace(P, backend="osqp", osqp={"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 20000}))
    plant = AxisPlant(P.model, P.dt)
    u, worst = 0.0, 0.0
    for k in range(80):
        fh = 25.0 if 10 <= k < 50 else 0.0
        daqp_.solve(plant.p, plant.v, u, fh, 0.0)
        osqp_.solve(plant.p, plant.v, u, fh, 0.0)
        worst = max(worst, abs(daqp_.du - osqp_.du))
        u += daqp_.du
        plant.step(u, fh)
    assert worst < 1e-3


def test_preview_reference_array_equals_held_float():
    P = GPCParams.from_dict(EXPERIMENT_MPC)
    a, b = AxisGPC(P), AxisGPC(P)
    a.solve(0.01, 0.1, 1.0, 3.0, 0.02)
    b.solve(0.01, 0.1, 1.0, 3.0, np.full(P.N, 0.02))
    assert a.du == pytest.approx(b.du, abs=1e-12)


def test_set_limits_tightens_the_force_bound_and_stays_feasible_from_outside():
    P = GPCParams.from_dict({**EXPERIMENT_MPC, **DU_2N})
    g = AxisGPC(P)
    g.set_limits(u_max=6.25)
    assert g.params.u_min == -6.25
    # u_prev = 12 N is outside the new box: the solver must move toward it at the du limit, not fail
    assert g.solve(0.0, 0.0, 12.0, 30.0, 0.0) != FALLBACK
    assert g.du == pytest.approx(P.du_min)

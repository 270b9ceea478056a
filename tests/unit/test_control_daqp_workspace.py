"""DaqpWorkspace (daqp through its C API) against daqp.Model, the wrapper it replaces: bit-identical solutions."""

from __future__ import annotations

import daqp
import numpy as np
import pytest

from experiment.control.chain import EXPERIMENT_MPC
from experiment.control.daqp_workspace import EXIT_OPTIMAL, DaqpWorkspace
from experiment.control.gpc import FALLBACK, AxisGPC, GPCParams


def _gpc() -> AxisGPC:
    return AxisGPC(GPCParams.from_dict({**EXPERIMENT_MPC, "dt": 0.001, "budget_us": None}))


def test_bit_identical_to_daqp_model_along_a_warm_started_sequence() -> None:
    """The same QP sequence (the GPC's own, with the input bound and the soft rows active at times) solved by
    daqp.Model (update f + bounds, solve) and by the workspace: every x, multiplier, exit flag and iteration count
    equal bit for bit, so the working set carried between solves is the same too."""
    g = _gpc()
    rng = np.random.default_rng(3)
    f, ub, lb = g.f.copy(), g.ub.copy(), g.lb.copy()
    sense = np.zeros(ub.shape[0], dtype=np.intc)
    ws = DaqpWorkspace(g.H, f, g.A, ub, lb, sense)
    model = daqp.Model()
    model.setup(g.H, f.copy(), g.A, ub.copy(), lb.copy(), sense.copy())
    p, v, u, iters = 0.0, 0.0, 0.0, []
    for k in range(400):
        fh = 20.0 * np.sin(k / 40.0) + rng.normal(0.0, 2.0)
        g.update_vectors(p, v, u, fh, 0.03 if k % 150 > 75 else 0.0)
        f[:], ub[:], lb[:] = g.f, g.ub, g.lb
        model.update(f=f.copy(), bupper=ub.copy(), blower=lb.copy())
        x_ref, _fval, flag_ref, info = model.solve()
        flag, it = ws.solve()
        assert (flag, it) == (flag_ref, info["iterations"])
        assert ws.x.tobytes() == x_ref.tobytes()
        assert ws.lam.tobytes() == info["lam"].tobytes()
        iters.append(it)
        u = float(np.clip(u + x_ref[0], -12.5, 12.5))
        p, v = p + 1e-3 * v, v + 1e-3 * (u + fh - 5.0 * v) / 2.0
    assert max(iters) > 2  # the working set changed along the way: the warm start was exercised


def test_rehearsing_solves_the_last_qp_again_and_changes_nothing() -> None:
    """Along a warm-started sequence, a workspace that solves each QP again after solving it (``rehearse``, as the
    MPC solver process does before a request is due) gives every x, multiplier, exit flag and iteration count of
    one that does not, bit for bit; the solve again leaves its own x and multipliers as they were. A fresh
    workspace (no optimal solve yet) has nothing to rehearse."""
    g = _gpc()
    rng = np.random.default_rng(5)
    pairs = []
    for _ in range(2):
        f, ub, lb = g.f.copy(), g.ub.copy(), g.lb.copy()
        pairs.append((DaqpWorkspace(g.H, f, g.A, ub, lb, np.zeros(ub.shape[0], dtype=np.intc)), f, ub, lb))
    (plain, *va), (again, *vb) = pairs
    assert again.rehearse() is False  # fresh: no working set to rehearse from
    p, v, u, iters = 0.0, 0.0, 0.0, []
    for k in range(400):
        fh = 20.0 * np.sin(k / 40.0) + rng.normal(0.0, 2.0)
        g.update_vectors(p, v, u, fh, 0.03 if k % 150 > 75 else 0.0)
        for f, ub, lb in (va, vb):
            f[:], ub[:], lb[:] = g.f, g.ub, g.lb
        got = plain.solve()
        assert again.solve() == got
        assert again.x.tobytes() == plain.x.tobytes() and again.lam.tobytes() == plain.lam.tobytes()
        assert again.rehearse() is True
        assert again.x.tobytes() == plain.x.tobytes() and again.lam.tobytes() == plain.lam.tobytes()
        iters.append(got[1])
        u = float(np.clip(u + plain.x[0], -12.5, 12.5))
        p, v = p + 1e-3 * v, v + 1e-3 * (u + fh - 5.0 * v) / 2.0
    assert max(iters) > 2  # the working set changed along the way


def test_arrays_are_read_in_place() -> None:
    g = _gpc()
    sense = np.zeros(g.ub.shape[0], dtype=np.intc)
    ws = DaqpWorkspace(g.H, g.f, g.A, g.ub, g.lb, sense)
    g.update_vectors(0.0, 0.0, 0.0, 15.0, 0.0)
    assert ws.solve()[0] == EXIT_OPTIMAL
    x1 = ws.x.copy()
    g.update_vectors(0.0, 0.0, 0.0, -15.0, 0.0)  # rewrites f and the bounds in place
    assert ws.solve()[0] == EXIT_OPTIMAL
    assert np.sign(x1[0]) == -np.sign(ws.x[0]) != 0.0


def test_refuses_arrays_it_could_not_read_in_place() -> None:
    g = _gpc()
    sense = np.zeros(g.ub.shape[0], dtype=np.intc)
    with pytest.raises(ValueError, match="C-contiguous float64"):
        DaqpWorkspace(g.H, g.f, np.asfortranarray(g.A), g.ub, g.lb, sense)
    with pytest.raises(ValueError, match="C-contiguous int32"):
        DaqpWorkspace(g.H, g.f, g.A, g.ub, g.lb, sense.astype(np.int64))
    with pytest.raises(ValueError, match="inconsistent QP shapes"):
        DaqpWorkspace(g.H, g.f, g.A, g.ub[:-1], g.lb, sense)


def test_inconsistent_bounds_are_a_failed_solve_and_the_gpc_falls_back() -> None:
    """A lower bound above its upper bound: daqp's update refuses it, the solve reports failure (never the
    previous solution) and AxisGPC returns the safe command."""
    g = _gpc()
    sense = np.zeros(g.ub.shape[0], dtype=np.intc)
    ub, lb = g.ub.copy(), g.lb.copy()
    ws = DaqpWorkspace(g.H, g.f, g.A, ub, lb, sense)
    assert ws.solve()[0] == EXIT_OPTIMAL
    lb[0], ub[0] = 1.0, -1.0
    assert ws.solve()[0] < 0
    ws.close()
    ws.close()  # idempotent

    def broken_bounds(*args: float) -> None:
        AxisGPC.update_vectors(g, *args)
        g.lb[0], g.ub[0] = 1.0, -1.0

    g.update_vectors = broken_bounds  # type: ignore[method-assign]
    assert g.solve(0.0, 0.0, 3.0, 0.0, 0.0) == FALLBACK
    assert g.du == g.safe_du(3.0) and g.event == "solver did not converge"


def test_a_failed_setup_does_not_raise_and_every_solve_reports_it() -> None:
    g = _gpc()
    sense = np.zeros(g.ub.shape[0], dtype=np.intc)
    ub, lb = g.ub.copy(), g.lb.copy()
    lb[0], ub[0] = 1.0, -1.0
    ws = DaqpWorkspace(g.H, g.f, g.A, ub, lb, sense)
    assert ws.setup_flag < 0
    assert ws.solve() == (ws.setup_flag, 0)
    lb[0], ub[0] = -1.0, 1.0  # a set-up is not retried by a solve: a new workspace is (AxisGPC.reset)
    assert ws.solve() == (ws.setup_flag, 0)

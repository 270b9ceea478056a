"""Generalized predictive control (paper Sec. III, Eq. 1-3, Table I) for one axis, solved online as a QP.

Model. The MPC model is the axis mass-spring-damper of :mod:`experiment.control.plant` sampled at the MPC period
``dt`` (Euler as the paper's Eq. 4, or ZOH). It is used in incremental (delta-u) form, state
``xi_k = (p_k, v_k, u_{k-1})`` and input ``du_k = u_k - u_{k-1}``, which removes steady-state errors. The human
force ``f_h`` is an unknown input, estimated each solve and held constant over the horizon (as the paper assumes).

Prediction (Eq. 2) over ``j = 1..N``, with ``du_{k+i} = 0`` for ``i >= Nc``::

    p_hat = Fp @ xi + hp * f_h + Phi_p @ dU        (and the same for v_hat with Fv, hv, Phi_v)

Cost (Eq. 3), with an optional weight ``q`` on the position error (the paper's q = 1; m^-2)::

    J = q * sum_{j=Nm..N} (r_{k+j} - p_hat_{k+j})^2 + lambda^2 * sum_{j=1..Nc} du_{k+j-1}^2

Constraints, all in physical units: ``du_min <= du <= du_max`` and ``u_min <= u <= u_max`` (hard, N);
``y_min <= p_hat <= y_max`` (m), ``v_min <= v_hat <= v_max`` (m/s, Table I lists it although Eq. 3 omits it;
switchable) and ``|a_hat| <= a_max`` (m/s^2, optional, from Experiment 1) are *soft*: each group has one
non-negative slack ``s`` (in the constraint's unit) with an exact L1 penalty ``rho * s`` in the cost, so the QP is
always feasible; a solve with ``s > 0`` is reported as a constraint violation. This goes beyond the paper, which
leaves infeasibility open.

The QP is condensed over the Nc future du's plus the slacks (Nc + 3 variables), built once: each solve only
updates the linear cost and the bounds. Constraint rows are normalised to unit norm (at dt = 1 ms their scales
differ by ~1e8). Solutions are clipped to the hard input bounds afterwards (OSQP returns solutions that break
bounds by about its tolerance) and the clip is counted. Backends: ``daqp`` (dense dual active set, warm started
from the previous working set, the default: fastest in ``phri bench controller``; driven through its C API by
:class:`experiment.control.daqp_workspace.DaqpWorkspace`, which reads f and the bounds in place), ``osqp`` (sparse
ADMM, warm started) and ``closed_form`` (unconstrained gain, the speed floor; clips u only).

Fallback: a solver error, non-convergence or an over-budget solve yields the safe command ``du`` that decays u
toward zero within the du limits, and the reason in ``AxisGPC.event``; ``solve`` never raises. After any failed
solve the warm-start state is reset.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp

from experiment.control.daqp_workspace import EXIT_OPTIMAL, DaqpWorkspace
from experiment.control.plant import AxisParams, Discretisation, discretise

Backend = Literal["daqp", "osqp", "closed_form"]

# solve status codes (recorded in the trace's `solver` column)
NOT_SOLVED, SOLVED, SOLVED_CLIPPED, FALLBACK = 0, 1, 2, -1
CLIP_TOL = 1e-9  # N: a clip smaller than this is rounding, not counted
INF = 1e30  # 'no bound' for the solvers (OSQP and daqp both treat |b| >= 1e30 as infinite)


@dataclass(frozen=True)
class GPCParams:
    """Controller parameters (Table I defaults). Horizons in MPC steps; ``dt`` is the MPC period (s)."""

    dt: float = 0.1
    N: int = 30
    Nc: int = 20
    Nm: int = 2
    lam: float = 0.3
    q: float = 1.0
    du_min: float = -2.0
    du_max: float = 2.0
    u_min: float = -10.0
    u_max: float = 10.0
    y_min: float = -6.0
    y_max: float = 6.0
    v_min: float = -0.5
    v_max: float = 0.5
    a_max: float | None = None
    constrain_y: bool = True
    constrain_v: bool = True
    rho: float = 1e4  # L1 penalty per unit of slack (per m, m/s or m/s^2 of violation)
    model: AxisParams = field(default_factory=AxisParams)
    discretisation: Discretisation = "euler"
    backend: Backend = "daqp"
    budget_us: float | None = None  # real time only: a solve slower than this (us) is discarded for the fallback
    osqp: dict[str, Any] = field(default_factory=lambda: dict(OSQP_SETTINGS))

    def __post_init__(self) -> None:
        errs = []
        if not self.dt > 0:
            errs.append("dt must be > 0 s")
        if self.N < 1 or self.Nc < 1:
            errs.append("N and Nc must be >= 1")
        if self.Nc > self.N:
            errs.append(f"Nc ({self.Nc}) must be <= N ({self.N})")
        if not 1 <= self.Nm <= self.N:
            errs.append(f"Nm ({self.Nm}) must be in 1..N")
        if self.lam < 0 or self.q <= 0:
            errs.append("lam must be >= 0 and q > 0")
        for lo, hi in (("du_min", "du_max"), ("u_min", "u_max"), ("y_min", "y_max"), ("v_min", "v_max")):
            if not getattr(self, lo) < getattr(self, hi):
                errs.append(f"{lo} must be < {hi}")
        if self.du_min > 0 or self.du_max < 0 or self.u_min > 0 or self.u_max < 0:
            errs.append("the du and u bounds must contain 0 (the safe command)")
        if self.a_max is not None and not self.a_max > 0:
            errs.append("a_max must be > 0")
        if self.rho <= 0:
            errs.append("rho must be > 0")
        if self.backend not in ("daqp", "osqp", "closed_form"):
            errs.append(f"unknown backend {self.backend!r}")
        if errs:
            raise ValueError("; ".join(errs))

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> GPCParams:
        """Build from a protocol mapping. Horizons may be given in seconds: ``N_s``, ``Nc_s``, ``Nm_s``."""
        d = dict(d or {})
        known = {f.name for f in fields(cls)}
        dt = float(d.get("dt", cls.dt))
        for key in ("N", "Nc", "Nm"):
            if f"{key}_s" in d:
                if key in d:
                    raise ValueError(f"give {key} or {key}_s, not both")
                d[key] = max(1, round(float(d.pop(f"{key}_s")) / dt))
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown controller parameter(s): {', '.join(sorted(unknown))}")
        if isinstance(d.get("model"), dict):
            d["model"] = AxisParams(**d["model"])
        if "osqp" in d:
            d["osqp"] = {**OSQP_SETTINGS, **d["osqp"]}
        return cls(**d)

    def describe(self) -> dict[str, Any]:
        """Parameters plus horizons in both steps and seconds (Table I's N = 30 is 3 s at 0.1 s, 30 ms at 1 ms)."""
        out = asdict(self)
        out.update(N_s=self.N * self.dt, Nc_s=self.Nc * self.dt, Nm_s=self.Nm * self.dt)
        return out


# Chosen with `phri bench controller --sweep` (see docs/controller.md): tight enough that the clip acts rarely,
# loose enough for p99 at the 1 kHz rate; polish off (it doubles the time for no gain after clipping).
OSQP_SETTINGS: dict[str, Any] = {
    "eps_abs": 1e-5,
    "eps_rel": 1e-5,
    "max_iter": 400,
    "polishing": False,
    "adaptive_rho": True,
    "check_termination": 10,
    "verbose": False,
    "warm_starting": True,
}


def prediction_matrices(params: GPCParams) -> dict[str, np.ndarray]:
    """Condensed prediction of p and v over j = 1..N (Eq. 2) for the incremental model.

    Returns ``Fp, Fv`` (N x 3, acting on ``xi = (p, v, u_prev)``), ``hp, hv`` (N, acting on f_h) and
    ``Phi_p, Phi_v`` (N x Nc, acting on dU). Built column by column from the model recursion.
    """
    A, B = discretise(params.model, params.dt, params.discretisation)
    N, Nc = params.N, params.Nc
    b = B[:, 0]
    Fp, Fv = np.zeros((N, 3)), np.zeros((N, 3))
    hp, hv = np.zeros(N), np.zeros(N)
    Phi_p, Phi_v = np.zeros((N, Nc)), np.zeros((N, Nc))

    def rollout(x0: np.ndarray, u_prev: float, f_h: float, dU: np.ndarray) -> np.ndarray:
        x, u, out = x0.copy(), u_prev, np.zeros((N, 2))
        for j in range(N):
            if j < Nc:
                u += dU[j]
            x = A @ x + b * (u + f_h)
            out[j] = x
        return out

    zero = np.zeros(Nc)
    for c, (x0, u0) in enumerate(((np.array([1.0, 0.0]), 0.0), (np.array([0.0, 1.0]), 0.0), (np.zeros(2), 1.0))):
        r = rollout(x0, u0, 0.0, zero)
        Fp[:, c], Fv[:, c] = r[:, 0], r[:, 1]
    r = rollout(np.zeros(2), 0.0, 1.0, zero)
    hp[:], hv[:] = r[:, 0], r[:, 1]
    for i in range(Nc):
        e = np.zeros(Nc)
        e[i] = 1.0
        r = rollout(np.zeros(2), 0.0, 0.0, e)
        Phi_p[:, i], Phi_v[:, i] = r[:, 0], r[:, 1]
    return {"Fp": Fp, "Fv": Fv, "hp": hp, "hv": hv, "Phi_p": Phi_p, "Phi_v": Phi_v}


class AxisGPC:
    """The GPC QP of one axis, built once; ``solve`` updates vectors only and returns the first du."""

    def __init__(self, params: GPCParams) -> None:
        self.params = params
        P = params
        m = prediction_matrices(P)
        self.m = m
        N, Nc = P.N, P.Nc
        w = np.zeros(N)
        w[P.Nm - 1 :] = 1.0  # j = Nm..N
        Phi_p = m["Phi_p"]
        # cost 0.5 z'Hz + f'z over z = (dU, s_y, s_v, s_a)
        Hu = 2.0 * (P.q * Phi_p.T @ (w[:, None] * Phi_p) + P.lam**2 * np.eye(Nc))
        self.n = Nc + 3
        H = np.zeros((self.n, self.n))
        H[:Nc, :Nc] = Hu
        # slack scaling s = sigma * z_s: sigma = 10 max|Phi| / rho makes the slack columns commensurate with the
        # dU columns and their linear cost O(max|Phi|); measured: OSQP needs ~10x fewer iterations than sigma = 1
        sig_y = max(np.abs(Phi_p).max(), 1e-12) * 10.0 / P.rho
        sig_v = max(np.abs(m["Phi_v"]).max(), 1e-12) * 10.0 / P.rho
        Phi_a = np.diff(np.vstack([np.zeros((1, Nc)), m["Phi_v"]]), axis=0) / P.dt  # a_j = (v_j - v_{j-1})/dt
        sig_a = max(np.abs(Phi_a).max(), 1e-12) * 10.0 / P.rho
        self.sigma = np.array([sig_y, sig_v, sig_a])
        self._sigma_f = (float(sig_y), float(sig_v), float(sig_a))  # the same values as floats, for the slack
        eps_s = float(np.trace(Hu)) / Nc  # a quadratic on the slacks too: keeps H positive definite, helps ADMM
        for k in range(3):
            H[Nc + k, Nc + k] = eps_s
        self.H = H
        self.G = -2.0 * P.q * (Phi_p.T * w)  # f_u = G @ (r - p_free)
        # constraint rows (general, beyond the simple bounds on z)
        rows, self._groups = [], []
        L = np.tril(np.ones((Nc, Nc)))
        rows.append(np.hstack([L, np.zeros((Nc, 3))]))  # u rows (hard)
        self._groups.append(("u", Nc))
        if P.constrain_y:
            sy = np.zeros((N, 3))
            sy[:, 0] = sig_y
            rows += [np.hstack([Phi_p, -sy]), np.hstack([Phi_p, sy])]
            self._groups += [("y_up", N), ("y_lo", N)]
        if P.constrain_v:
            sv = np.zeros((N, 3))
            sv[:, 1] = sig_v
            rows += [np.hstack([m["Phi_v"], -sv]), np.hstack([m["Phi_v"], sv])]
            self._groups += [("v_up", N), ("v_lo", N)]
        if P.a_max is not None:
            sa = np.zeros((N, 3))
            sa[:, 2] = sig_a
            rows += [np.hstack([Phi_a, -sa]), np.hstack([Phi_a, sa])]
            self._groups += [("a_up", N), ("a_lo", N)]
        A = np.vstack(rows)
        self.row_scale = 1.0 / np.maximum(np.linalg.norm(A, axis=1), 1e-300)
        self.A = A * self.row_scale[:, None]
        self.n_rows = A.shape[0]
        # bounds: simple bounds on z first (daqp convention), then the general rows. Every bound is affine in
        # xi4 = (p, v, u_prev, f_h): row bound = c - M @ xi4, precomputed (scaled) so a solve costs few numpy calls
        self._ramp = np.arange(1, Nc + 1, dtype=float)
        F4p = np.hstack([m["Fp"], m["hp"][:, None]])  # p_free = F4p @ xi4
        F4v = np.hstack([m["Fv"], m["hv"][:, None]])
        e_v = np.array([0.0, 1.0, 0.0, 0.0])
        F4a = np.diff(np.vstack([e_v, F4v]), axis=0) / P.dt  # a_free = F4a @ xi4
        self._free = {"y": F4p, "v": F4v, "a": F4a}
        self._Gx = self.G @ F4p  # f_u = G @ r - Gx @ xi4
        # one buffer [f | ub | lb] so that all vectors a solve needs are one affine map of xi5 = (p, v, u_prev,
        # f_h, r) (r = a reference held over the horizon): buf = C + M5 @ xi5, i.e. two numpy calls per solve
        n_all = self.n + self.n_rows
        self._buf = np.zeros(self.n + 2 * n_all)
        self.f = self._buf[: self.n]
        self.ub = self._buf[self.n : self.n + n_all]
        self.lb = self._buf[self.n + n_all :]
        self._F4p = F4p
        self._G_sum = self.G.sum(axis=1)
        self._xi5 = np.zeros(5)
        self._tmp = np.zeros(self._buf.size)
        self._build_affine()
        self._buf[:] = self._C  # a valid problem (xi = 0) for the solver set-up
        self.du = 0.0
        self.slack = 0.0
        self.iterations = 0
        self.event = ""
        self.clip_count = 0
        self.max_bound_violation = 0.0  # largest amount by which a raw solution broke a hard input bound (N)
        self.solve_us = 0.0
        self.z = np.zeros(self.n)
        self._setup_backend()

    # ----------------------------------------------------------------------------------------------------
    def _setup_backend(self) -> None:
        P = self.params
        if P.backend == "daqp":
            self._sense = np.zeros(self.n + self.n_rows, dtype=np.intc)
            self._daqp = DaqpWorkspace(self.H, self.f, self.A, self.ub, self.lb, self._sense)
        elif P.backend == "osqp":
            import osqp

            Aall = sp.vstack([sp.eye(self.n, format="csc"), sp.csc_matrix(self.A)], format="csc")
            self._osqp = osqp.OSQP()
            self._osqp.setup(
                P=sp.triu(sp.csc_matrix(self.H), format="csc"),
                q=self.f,
                A=Aall,
                l=self.lb,
                u=self.ub,
                **{**OSQP_SETTINGS, **P.osqp},
            )
        else:
            Nc = P.Nc
            self._K = np.linalg.solve(self.H[:Nc, :Nc], np.eye(Nc))[0]  # first row of H^-1
            self._z_cf = np.zeros(self.n)

    def rehearse(self) -> None:
        """Solve the last QP again in place, its data into cache for the next solve and nothing changed
        (:meth:`DaqpWorkspace.rehearse`; daqp only, and only after an optimal solve)."""
        if self.params.backend == "daqp":
            self._daqp.rehearse()

    def reset(self) -> None:
        """Forget warm-start state (after a failed solve, an e-stop reset or a condition change)."""
        self.z = np.zeros(self.n)
        if self.params.backend == "daqp":  # a fresh workspace, set up now so the next solve pays no setup
            self._daqp.close()
            self._daqp = DaqpWorkspace(self.H, self.f, self.A, self.ub, self.lb, self._sense)
        elif self.params.backend == "osqp":
            self._osqp.warm_start(x=np.zeros(self.n), y=np.zeros(self.n + self.n_rows))

    def set_limits(self, **limits: float | None) -> None:
        """Change bounds at run time (e.g. a condition's force limit): keys u_max (sets u_min = -u_max unless
        given), u_min, y_min, y_max, v_max (sets v_min = -v_max), v_min, a_max. Structural changes (turning a
        constraint group on or off) need a new AxisGPC."""
        upd = {k: v for k, v in limits.items() if v is not None}
        if "u_max" in upd and "u_min" not in upd:
            upd["u_min"] = -upd["u_max"]
        if "v_max" in upd and "v_min" not in upd:
            upd["v_min"] = -upd["v_max"]
        if "a_max" in upd and self.params.a_max is None:
            raise ValueError("a_max was not enabled at construction")
        self.params = replace(self.params, **upd)
        self._build_affine()

    # ----------------------------------------------------------------------------------------------------
    def _build_affine(self) -> None:
        """(Re)build ``C`` and ``M5`` of ``[f | ub | lb] = C + M5 @ xi5`` from the current limits."""
        P, Nc, n, n_all = self.params, self.params.Nc, self.n, self.n + self.n_rows
        C, M5 = np.zeros(self._buf.size), np.zeros((self._buf.size, 5))
        # f: f_u = G @ (r - F4p @ xi4); slack costs rho * sigma
        M5[:Nc, :4] = -self._Gx
        M5[:Nc, 4] = self._G_sum
        C[Nc:n] = P.rho * self.sigma
        ub, lb = n, n + n_all  # offsets of ub and lb in the buffer
        C[ub : ub + Nc], C[lb : lb + Nc] = P.du_max, P.du_min  # simple bounds on dU
        C[ub + Nc : ub + n], C[lb + Nc : lb + n] = INF, 0.0  # slacks >= 0
        rs_u = self.row_scale[:Nc]
        C[ub + n : ub + n + Nc], M5[ub + n : ub + n + Nc, 2] = P.u_max * rs_u, -rs_u  # (u_max - u_prev) * rs
        C[lb + n : lb + n + Nc], M5[lb + n : lb + n + Nc, 2] = P.u_min * rs_u, -rs_u
        self._relax_up = self._ramp * P.du_min * rs_u  # u rows stay reachable within the du limits
        self._relax_lo = self._ramp * P.du_max * rs_u
        lim = {"y": (P.y_min, P.y_max), "v": (P.v_min, P.v_max), "a": (-(P.a_max or INF), P.a_max or INF)}
        o = n + Nc
        for name, k in self._groups[1:]:
            kind, side = name.split("_")
            rs = self.row_scale[o - n : o - n + k]
            up, lo = slice(ub + o, ub + o + k), slice(lb + o, lb + o + k)
            if side == "up":
                C[up], M5[up, :4], C[lo] = lim[kind][1] * rs, -self._free[kind] * rs[:, None], -INF
            else:
                C[lo], M5[lo, :4], C[up] = lim[kind][0] * rs, -self._free[kind] * rs[:, None], INF
            o += k
        self._C, self._M5 = C, M5
        self._ub_u = self.ub[n : n + Nc]
        self._lb_u = self.lb[n : n + Nc]

    def update_vectors(self, p: float, v: float, u_prev: float, f_h: float, r: float | np.ndarray) -> None:
        """Fill f, ub, lb for this solve; ``r`` is the reference over j = 1..N (array) or held (float)."""
        xi = self._xi5
        xi[0], xi[1], xi[2], xi[3] = p, v, u_prev, f_h
        if isinstance(r, float):
            xi[4] = r
            np.dot(self._M5, xi, out=self._tmp)
            np.add(self._C, self._tmp, out=self._buf)
        else:
            xi[4] = 0.0
            np.dot(self._M5, xi, out=self._tmp)
            np.add(self._C, self._tmp, out=self._buf)
            self.f[: self.params.Nc] += self.G @ r
        P = self.params
        if u_prev > P.u_max or u_prev < P.u_min:  # only then can the du limits not reach the box in one step
            np.maximum(self._ub_u, self._relax_up, out=self._ub_u)
            np.minimum(self._lb_u, self._relax_lo, out=self._lb_u)

    def solve(self, p: float, v: float, u_prev: float, f_h: float, r: float | np.ndarray) -> int:
        """One GPC solve from the measured state; ``r`` is the reference (m) over j = 1..N, or a float held
        over the horizon (the fast path).

        Sets ``self.du`` (the first increment, already clipped to the hard bounds), ``self.slack`` (largest
        violation of a soft constraint group in its own unit), ``self.event`` and returns a status code.
        """
        P = self.params
        t0 = time.perf_counter_ns()
        self.event = ""
        try:
            self.update_vectors(p, v, u_prev, f_h, r)
            ok, z, iters = self.solve_backend()
        except Exception as exc:  # a solver that raises must never take the tick down
            ok, z, iters = False, None, 0
            self.event = f"solver exception: {type(exc).__name__}: {exc}"
        self.solve_us = (time.perf_counter_ns() - t0) / 1e3
        self.iterations = iters
        if ok and P.budget_us is not None and self.solve_us > P.budget_us:
            ok = False
            self.event = f"solve over budget: {self.solve_us:.0f} us > {P.budget_us:.0f} us"
        if not ok:
            if not self.event:
                self.event = "solver did not converge"
            self.reset()
            self.du = self.safe_du(u_prev)
            self.slack = 0.0
            return FALLBACK
        assert z is not None
        self.z = z
        du = float(z[0])
        if P.backend == "closed_form":
            self.slack = 0.0
        else:
            (sy, sv, sa), nc = self._sigma_f, P.Nc
            self.slack = max(z.item(nc) * sy, z.item(nc + 1) * sv, z.item(nc + 2) * sa, 0.0)
        lo = max(P.du_min, P.u_min - u_prev)
        hi = min(P.du_max, P.u_max - u_prev)
        if lo > hi:  # u_prev outside the box: move toward it at the du limit
            lo = hi = P.du_min if u_prev > P.u_max else P.du_max
        clipped = min(max(du, lo), hi)
        viol = max(lo - du, du - hi, 0.0)
        self.max_bound_violation = max(self.max_bound_violation, viol)
        self.du = clipped
        if viol > CLIP_TOL:
            self.clip_count += 1
            return SOLVED_CLIPPED
        return SOLVED

    def safe_du(self, u_prev: float) -> float:
        """The fallback increment: decay u toward zero force within the du limits."""
        P = self.params
        return min(max(-u_prev, P.du_min), P.du_max)

    def update_solver_settings(self, **settings: Any) -> None:
        """Change the live solver's settings (OSQP only, e.g. ``max_iter``); other backends have none to change."""
        if self.params.backend != "osqp":
            raise ValueError(f"backend {self.params.backend!r}: no live solver settings (osqp only)")
        self._osqp.update_settings(**settings)

    def solve_backend(self) -> tuple[bool, np.ndarray | None, int]:
        """One QP solve on the configured backend from the vectors :meth:`update_vectors` set; returns (ok, z,
        iterations). :meth:`solve` calls it inside its own try/except."""
        P = self.params
        if P.backend == "daqp":  # reads f, ub, lb in place; z is the workspace's buffer (the next solve's too)
            d = self._daqp
            exitflag, iters = d.solve()
            return exitflag == EXIT_OPTIMAL, d.x, iters
        if P.backend == "osqp":
            s = self._osqp
            s.update(q=self.f, l=self.lb, u=self.ub)
            res = s.solve(raise_error=False)  # a failed solve is a status here, handled by the fallback
            ok = res.info.status_val == 1  # "solved" only: an inaccurate ADMM iterate is not a safe answer
            return ok, res.x, int(res.info.iter)
        Nc = P.Nc
        z = self._z_cf
        z[0] = -float(self._K @ self.f[:Nc])
        return True, z, 0


class PlanarGPC:
    """The two axes' GPC QPs solved as one, with the force bound on the 2-D norm (``force_bound: norm``).

    The per-axis QPs bound each axis, ``|u_x|, |u_y| <= u_max``, so the force the participant feels can reach
    ``sqrt(2) u_max``. Here the joint QP over ``z = (z_x, z_y)`` (block-diagonal cost and per-axis rows, built
    from the two :class:`AxisGPC`) adds, for every step ``j`` of the control horizon, the ``sides`` linear rows
    of a regular polygon inscribed in the circle of radius ``u_max``::

        cos(t_k) u_x,j + sin(t_k) u_y,j <= u_max cos(pi / sides),   t_k = 2 pi (k + 1/2) / sides

    so that ``|u_j| <= u_max`` for every planned force (at worst ``cos(pi/sides)`` u_max along a vertex-free
    direction: 98.1 % with 16 sides). After the solve the first move is clipped per axis (as in AxisGPC) and
    radially to ``|u| <= u_max`` (exact, counted). daqp backend only; the per-axis path is unchanged when the
    option is off. Fallback: both axes decay toward zero (``AxisGPC.safe_du``).
    """

    def __init__(self, x: AxisGPC, y: AxisGPC, sides: int = 16) -> None:
        if x.params.backend != "daqp" or y.params.backend != "daqp":
            raise ValueError("force_bound: norm needs the daqp backend")
        if x.params.Nc != y.params.Nc:
            raise ValueError("force_bound: norm needs the same Nc on both axes")
        if sides < 4:
            raise ValueError("norm_sides must be >= 4")
        self.ax, self.sides = (x, y), int(sides)
        Nc, nx, ny = x.params.Nc, x.n, y.n
        self.nx, self.n = nx, nx + ny
        self.H = np.zeros((self.n, self.n))
        self.H[:nx, :nx], self.H[nx:, nx:] = x.H, y.H
        t = 2.0 * np.pi * (np.arange(self.sides) + 0.5) / self.sides  # vertices on the axes and the diagonals
        self._cs = np.stack([np.cos(t), np.sin(t)], axis=1)  # (sides, 2)
        L = np.tril(np.ones((Nc, Nc)))
        poly = np.zeros((self.sides * Nc, self.n))
        for k, (c, s) in enumerate(self._cs):
            poly[k * Nc : (k + 1) * Nc, :Nc] = c * L
            poly[k * Nc : (k + 1) * Nc, nx : nx + Nc] = s * L
        self._poly_scale = 1.0 / np.linalg.norm(poly, axis=1)
        rows_x, rows_y = x.A, y.A
        A = np.zeros((rows_x.shape[0] + rows_y.shape[0] + poly.shape[0], self.n))
        A[: rows_x.shape[0], :nx] = rows_x
        A[rows_x.shape[0] : rows_x.shape[0] + rows_y.shape[0], nx:] = rows_y
        A[rows_x.shape[0] + rows_y.shape[0] :] = poly * self._poly_scale[:, None]
        self.A = A
        self.n_poly = poly.shape[0]
        m = self.n + A.shape[0]
        self.f, self.ub, self.lb = np.zeros(self.n), np.zeros(m), np.zeros(m)
        self._sense = np.zeros(m, dtype=np.int32)
        self.du = np.zeros(2)
        self.slack = 0.0
        self.event = ""
        self.solve_us = 0.0
        self.clip_count = 0
        self._fill(np.zeros(2))
        self._model = self._setup()

    def _setup(self) -> DaqpWorkspace:
        return DaqpWorkspace(self.H, self.f, self.A, self.ub, self.lb, self._sense)

    def reset(self) -> None:
        for g in self.ax:
            g.reset()
        self._model.close()
        self._model = self._setup()

    def rehearse(self) -> None:
        """The joint QP solved again in place (:meth:`AxisGPC.rehearse`)."""
        self._model.rehearse()

    @property
    def u_max(self) -> float:
        return min(self.ax[0].params.u_max, self.ax[1].params.u_max, -self.ax[0].params.u_min, -self.ax[1].params.u_min)

    def _fill(self, u_prev: np.ndarray) -> None:
        """Joint f, ub, lb from the axes' (already updated) vectors and the polygon's bounds."""
        x, y = self.ax
        nx, n = self.nx, self.n
        self.f[:nx], self.f[nx:] = x.f, y.f
        # simple bounds of z first, then the x rows, the y rows, the polygon rows (daqp's layout)
        rx, ry = x.n_rows, y.n_rows
        for buf, bx, by in ((self.ub, x.ub, y.ub), (self.lb, x.lb, y.lb)):
            buf[:nx], buf[nx:n] = bx[: x.n], by[: y.n]
            buf[n : n + rx], buf[n + rx : n + rx + ry] = bx[x.n :], by[y.n :]
        o = n + rx + ry
        r = self.u_max * np.cos(np.pi / self.sides)
        Nc = x.params.Nc
        for k, (c, s) in enumerate(self._cs):
            rows = slice(o + k * Nc, o + (k + 1) * Nc)
            self.ub[rows] = (r - c * u_prev[0] - s * u_prev[1]) * self._poly_scale[k * Nc : (k + 1) * Nc]
            self.lb[rows] = -INF
        # the previous force outside the polygon (a bound just lowered): the du limits may not reach it at once
        if np.hypot(*u_prev) > r:
            self.ub[o:] = np.maximum(self.ub[o:], 0.0)

    def solve(self, p: np.ndarray, v: np.ndarray, u_prev: np.ndarray, f_h: np.ndarray, r: Any) -> int:
        """One joint solve; ``r`` per axis (floats or horizon arrays, as AxisGPC.solve). Sets ``du`` (2,)."""
        t0 = time.perf_counter_ns()
        self.event = ""
        x, y = self.ax
        ok, z = False, None
        try:
            for i, g in enumerate(self.ax):
                g.update_vectors(float(p[i]), float(v[i]), float(u_prev[i]), float(f_h[i]), r[i])
            self._fill(u_prev)
            exitflag, _iters = self._model.solve()
            z, ok = self._model.x, exitflag == EXIT_OPTIMAL
        except Exception as exc:  # noqa: BLE001 - a solver that raises must never take the tick down
            self.event = f"solver exception: {type(exc).__name__}: {exc}"
        self.solve_us = (time.perf_counter_ns() - t0) / 1e3
        budget = x.params.budget_us
        if ok and budget is not None and self.solve_us > budget:
            ok, self.event = False, f"solve over budget: {self.solve_us:.0f} us > {budget:.0f} us"
        if not ok:
            self.event = self.event or "solver did not converge"
            self.reset()
            self.du[:] = (x.safe_du(float(u_prev[0])), y.safe_du(float(u_prev[1])))
            self.slack = 0.0
            return FALLBACK
        assert z is not None
        nc, nx = x.params.Nc, self.nx
        self.slack = max(
            0.0,
            *(float(z[nc + k]) * x.sigma[k] for k in range(3)),
            *(float(z[nx + nc + k]) * y.sigma[k] for k in range(3)),
        )
        du = np.array([float(z[0]), float(z[nx])])
        out = du.copy()
        for i, g in enumerate(self.ax):
            P = g.params
            lo, hi = max(P.du_min, P.u_min - u_prev[i]), min(P.du_max, P.u_max - u_prev[i])
            if lo > hi:
                lo = hi = P.du_min if u_prev[i] > P.u_max else P.du_max
            out[i] = min(max(out[i], lo), hi)
        u = u_prev + out
        norm = float(np.hypot(*u))
        if norm > self.u_max and norm > np.hypot(*u_prev):  # never grow beyond the bound
            out = u * (max(self.u_max, 0.0) / norm) - u_prev
        self.du[:] = out
        if float(np.abs(out - du).max()) > CLIP_TOL:
            self.clip_count += 1
            return SOLVED_CLIPPED
        return SOLVED

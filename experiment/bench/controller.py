"""``phri bench controller``: per-tick GPC latency for both axes at Table I sizes (N = 30, Nc = 20), dt = 1 ms.

Method. One realistic closed loop is run first with the default backend (daqp): Table I plant per axis at 1 ms,
the experiments' weights and limits (|u| <= 12.5 N, |y| <= 0.1 m, |v| <= 0.6 m/s), a scripted human who pushes
harder than the force limit on both axes and reference steps, so the input bound and the soft rows become active.
The QP inputs of every tick (p, v, u_prev, f_h, reference) are recorded, and that same sequence is then solved by
every backend in the same run: ``controller`` (daqp, the default), ``osqp``, ``cvxpy`` with parameters (what a
researcher writes first; a prefix of the sequence, since it is ~100x slower) and ``closed_form`` (the
unconstrained gain, the floor). Times are per tick, both axes together, with the garbage collector off, and (unless
``--no-realtime``) under the RT process's settings: SCHED_FIFO, pinned to one CPU, single-threaded BLAS.
``--sweep`` adds OSQP tolerance settings against their error from the daqp solution.
"""

from __future__ import annotations

import argparse
import gc
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from experiment.control.chain import EXPERIMENT_MPC
from experiment.control.gpc import AxisGPC, GPCParams
from experiment.control.plant import AxisPlant


def bench_params() -> GPCParams:
    return GPCParams.from_dict({**EXPERIMENT_MPC, "dt": 0.001, "budget_us": 1e9})


def human_force(t: float) -> tuple[float, float]:
    """Pushes of 20 N (above the 12.5 N limit) alternating in direction on both axes, with rest in between."""
    phase = t % 2.0
    fx = 20.0 if 0.2 <= phase < 0.9 else (-20.0 if 1.2 <= phase < 1.7 else 0.0)
    fy = -18.0 if 0.5 <= phase < 1.1 else (16.0 if 1.4 <= phase < 1.9 else 0.0)
    return fx, fy


def record_sequence(ticks: int, seed: int = 0) -> np.ndarray:
    """Closed loop with the daqp controller; returns (ticks, 2, 4 + N) rows of (p, v, u_prev, f_h, r_1..r_N)."""
    P = bench_params()
    rng = np.random.default_rng(seed)
    ctrl = [AxisGPC(P) for _ in range(2)]
    plants = [AxisPlant(P.model, P.dt, noise_std=1e-5, rng=rng) for _ in range(2)]
    u = [0.0, 0.0]
    seq = np.zeros((ticks, 2, 4 + P.N))
    for k in range(ticks):
        t = k * P.dt
        fh = human_force(t)
        ref = 0.03 if (t % 3.0) > 1.5 else 0.0
        for i in range(2):
            y = plants[i].measure()
            row = seq[k, i]
            row[0], row[1], row[2], row[3] = y, plants[i].v, u[i], fh[i]
            row[4:] = ref
            ctrl[i].solve(y, plants[i].v, u[i], fh[i], row[4:])
            u[i] += ctrl[i].du
            plants[i].step(u[i], fh[i])
    return seq


def time_backend(P: GPCParams, seq: np.ndarray, pace_s: float = 0.0) -> dict[str, float]:
    """Time both axes' solve per row of ``seq``: back to back (hot caches, the default), or with ``pace_s`` > 0
    one row per ``pace_s`` (s) on the loop's clock, sleeping in between as the loop does between its MPC ticks."""
    ctrl = [AxisGPC(P) for _ in range(2)]
    n = seq.shape[0]
    per_tick = np.zeros(n)
    iters = np.zeros(n)
    du = np.zeros((n, 2))
    clock = None
    if pace_s > 0:
        from experiment.rt.clock import RealClock

        clock = RealClock(pace_s)
        clock.start()
    gc.disable()
    try:
        for k in range(n):
            if clock is not None:
                clock.wait()
            t0 = time.perf_counter_ns()
            for i in range(2):
                row = seq[k, i]
                ctrl[i].solve(row[0], row[1], row[2], row[3], float(row[4]))
            per_tick[k] = (time.perf_counter_ns() - t0) / 1e3
            iters[k] = ctrl[0].iterations + ctrl[1].iterations
            du[k] = ctrl[0].du, ctrl[1].du
    finally:
        gc.enable()
    u_after = seq[:, :, 2] + du
    viol = np.maximum(np.maximum(u_after - P.u_max, P.u_min - u_after), 0.0).max()
    return {
        "p50_us": float(np.percentile(per_tick, 50)),
        "p99_us": float(np.percentile(per_tick, 99)),
        "max_us": float(per_tick.max()),
        "iterations_p50": float(np.percentile(iters, 50)),
        "iterations_max": float(iters.max()),
        "clip_count": int(ctrl[0].clip_count + ctrl[1].clip_count),
        "raw_bound_violation": float(max(c.max_bound_violation for c in ctrl)),
        "max_input_bound_violation": float(viol),
        "fallbacks": int(sum(1 for c in ctrl if c.event)),
        "ticks": n,
        "_du": du,
    }


class CvxpyGPC:
    """The same condensed QP written with cvxpy Parameters (DPP), re-solved each tick."""

    def __init__(self, ref: AxisGPC) -> None:
        import cvxpy as cp

        self.ref = ref
        n, m = ref.n, ref.n_rows
        self.z = cp.Variable(n)
        self.f = cp.Parameter(n)
        self.lb = cp.Parameter(n + m)
        self.ub = cp.Parameter(n + m)
        H = 0.5 * (ref.H + ref.H.T)
        Aall = np.vstack([np.eye(n), ref.A])
        cons = [Aall @ self.z <= self.ub, Aall @ self.z >= self.lb]
        self.prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(self.z, cp.psd_wrap(H)) + self.f @ self.z), cons)
        self.du = 0.0

    def solve(self, p: float, v: float, u_prev: float, f_h: float, r: np.ndarray) -> None:
        ref = self.ref
        ref.update_vectors(p, v, u_prev, f_h, r)
        self.f.value = ref.f
        self.lb.value = np.clip(ref.lb, -1e6, 1e6)
        self.ub.value = np.clip(ref.ub, -1e6, 1e6)
        self.prob.solve(warm_start=True)
        P = ref.params
        du = float(self.z.value[0])
        self.du = min(max(du, max(P.du_min, P.u_min - u_prev)), min(P.du_max, P.u_max - u_prev))


def time_cvxpy(P: GPCParams, seq: np.ndarray) -> dict[str, float]:
    ctrl = [CvxpyGPC(AxisGPC(replace(P, backend="closed_form"))) for _ in range(2)]
    n = seq.shape[0]
    per_tick = np.zeros(n)
    du = np.zeros((n, 2))
    for k in range(n):
        t0 = time.perf_counter_ns()
        for i in range(2):
            row = seq[k, i]
            ctrl[i].solve(row[0], row[1], row[2], row[3], row[4:])
        per_tick[k] = (time.perf_counter_ns() - t0) / 1e3
        du[k] = ctrl[0].du, ctrl[1].du
    return {
        "p50_us": float(np.percentile(per_tick, 50)),
        "p99_us": float(np.percentile(per_tick, 99)),
        "max_us": float(per_tick.max()),
        "ticks": n,
        "_du": du,
    }


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ticks", type=int, default=6000, help="closed-loop ticks (>= 5000 for the issue's figure)")
    p.add_argument("--cvxpy-ticks", type=int, default=1000, help="prefix of the sequence solved by cvxpy")
    p.add_argument("--sweep", action="store_true", help="also sweep OSQP tolerances (speed vs accuracy)")
    p.add_argument("--json", type=Path, help="write the results as JSON")
    p.add_argument(
        "--no-realtime", action="store_true", help="do not pin/SCHED_FIFO the benchmark like the RT loop process"
    )


def run(args: argparse.Namespace) -> int:
    P = bench_params()
    if not args.no_realtime:  # the controller runs in the RT process: measure it under the same settings
        from experiment.rt.realtime import apply_realtime

        print(apply_realtime(priority=50, cpu=-1, lock_memory=False, freeze_gc=False))
    print(f"GPC benchmark: N={P.N} ({P.N * P.dt * 1e3:.0f} ms), Nc={P.Nc}, dt={P.dt * 1e3:.0f} ms, 2 axes, "
          f"{args.ticks} ticks")  # fmt: skip
    seq = record_sequence(args.ticks)
    results: dict[str, dict] = {}
    results["controller"] = time_backend(P, seq)
    results["osqp"] = time_backend(replace(P, backend="osqp"), seq)
    results["closed_form"] = time_backend(replace(P, backend="closed_form"), seq)
    try:
        results["cvxpy"] = time_cvxpy(P, seq[: args.cvxpy_ticks])
    except ImportError:
        print("cvxpy is not installed (pip install -e '.[bench]'): skipped")
    ref_du = results["controller"]["_du"]
    for r in results.values():
        du = r.pop("_du")
        r["max_du_error_vs_daqp"] = float(np.abs(du - ref_du[: du.shape[0]]).max())
    if args.sweep:
        for eps in (1e-3, 1e-4, 1e-5, 1e-6):
            r = time_backend(replace(P, backend="osqp", osqp={"eps_abs": eps, "eps_rel": eps}), seq)
            r["max_du_error_vs_daqp"] = float(np.abs(r.pop("_du") - ref_du).max())
            results[f"osqp_eps{eps:g}"] = r
    print(f"{'backend':<16}{'p50 us':>9}{'p99 us':>9}{'max us':>9}{'iters p50':>10}{'clips':>7}"
          f"{'bound viol':>12}{'|du-daqp| N':>13}")  # fmt: skip
    for name, r in results.items():
        label = "controller(daqp)" if name == "controller" else name
        print(
            f"{label:<16}{r['p50_us']:9.1f}{r['p99_us']:9.1f}{r['max_us']:9.1f}"
            f"{r.get('iterations_p50', float('nan')):10.0f}{r.get('clip_count', 0):7d}"
            f"{r.get('max_input_bound_violation', 0.0):12.2e}{r['max_du_error_vs_daqp']:13.2e}"
        )
    c, x = results["controller"], results.get("cvxpy")
    floor = results["closed_form"]["p99_us"]
    ratio = c["p99_us"] / floor if floor > 0 else float("inf")
    print(f"controller p99 / closed-form floor p99 (same run): {ratio:.2f}x "
          f"(target <= 2.5x: {'met' if ratio <= 2.5 else 'NOT met'})")  # fmt: skip
    if x:
        speedup = x["p99_us"] / c["p99_us"]
        print(f"controller p99 {c['p99_us']:.1f} us (target <= 60), {speedup:.0f}x faster than cvxpy at p99 "
              f"(target >= 20x: {'met' if speedup >= 20 else 'NOT met'}); input bounds exact to "
              f"{c['max_input_bound_violation']:.1e} N")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    return 0

"""``phri bench rate``: the evidence for the experiments' MPC period (multi-rate: MPC below the 1 kHz loop).

Closed loop of the whole chain (estimator -> GPC -> admittance -> position loop) on the simulated device at 1 kHz,
Experiment 2 style: the robot holds the centre while a scripted human pushes 20 N on x for 1.5 s (then lets go)
and 10 N on y. For each MPC period (N = 30, Nc = 20 steps at that period) and the very-high (250 N) and
identified (12.5 N) force limits it prints how well the centre is held (peak and RMS displacement), whether the
force limit holds, the soft-constraint violations, and the mean MPC cost per 1 ms tick.

``--du`` studies the force-rate limit instead (the experiments' 10 ms period; ``du_min/du_max`` = -/+2, 5, 20 N
per MPC step against 250, 25 and 12.5 N force limits): displacement and ``t90``, the time from the x push's onset
until the command on x first reaches 90 % of what resists the push at its end (the mean over its last 0.1 s).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from experiment.control.chain import EXPERIMENT_MPC
from experiment.devices.base import DeviceSpec
from experiment.devices.sim import SimDevice
from experiment.rt.clock import PERIOD_S, VirtualClock
from experiment.rt.recorder import COL, Recorder
from experiment.rt.rig import ConditionSpec, Rig, RigConfig

PERIODS_MS = (1, 2, 5, 10, 20, 50)
DU_STEPS_N = (2.0, 5.0, 20.0)  # --du: force change per MPC step (N)
DU_LIMITS_N = (250.0, 25.0, 12.5)
PUSH_X_S = (0.5, 2.0)  # the x push: onset, end (s)
#: the sim handle with a 1 m workspace: the study measures how far the pushes move the handle (beyond the real
#: 0.15 m at the 12.5 N limit), so the supervisor's workspace monitor must not end the run; the limiter still clips
STUDY_SPEC = DeviceSpec(name="sim", workspace_m=(1.0, 1.0))


class Pushes:
    def force(self, t: float, p: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
        out[0] = 20.0 if PUSH_X_S[0] <= t < PUSH_X_S[1] else 0.0
        out[1] = 10.0 if 1.0 <= t < 2.5 else 0.0


def run_one(period_ms: int, force_N: float, seconds: float = 4.0, du_N: float | None = None) -> dict[str, float]:
    """One closed loop through the :class:`~experiment.rt.rig.Rig` (supervisor and independent limiter included),
    in virtual time, recorded to memory. ``du_N``: the force change allowed per MPC step (N; None: the
    experiments' ``EXPERIMENT_MPC``)."""
    dev = SimDevice(human=Pushes(), seed=0, spec=STUDY_SPEC)
    dev.open()
    mpc = {**EXPERIMENT_MPC, "dt": period_ms / 1000.0}
    if du_N is not None:
        mpc.update(du_min=-du_N, du_max=du_N)
    rig = Rig(RigConfig(chain={"mpc": mpc}), device=dev)
    rec = Recorder(None)
    rig.start(ConditionSpec(limits={"force_N": force_N}), rec)
    n = int(seconds / PERIOD_S)
    t0 = time.perf_counter()
    rig.run(VirtualClock(PERIOD_S), max_ticks=n)
    wall = time.perf_counter() - t0
    summary = rig.stop()
    a = rec.array()
    chain = rig.chain
    umax = float(np.abs(a[:, [COL["usx"], COL["usy"]]]).max())
    slack = float(a[:, COL["slack"]].max())
    solve_us = float(a[:, COL["solve_us"]].sum())
    d = np.hypot(a[:, COL["px"]], a[:, COL["py"]])
    t, resist = a[:, COL["t"]], -a[:, COL["usx"]]  # the command against the +x push
    onset, end = PUSH_X_S
    final = float(resist[(t >= end - 0.1) & (t < end)].mean())
    reached = np.flatnonzero((t >= onset) & (t < end) & (resist >= 0.9 * final))
    t90 = float(t[reached[0]] - onset) if final > 0 and reached.size else float("nan")
    return {
        "period_ms": period_ms,
        "force_N": force_N,
        "horizon_s": 30 * period_ms / 1000.0,
        "peak_disp_mm": float(d.max() * 1e3),
        "rms_disp_mm": float(np.sqrt(np.mean(d**2)) * 1e3),
        "peak_u_safe_N": umax,
        "max_slack": slack,
        "mpc_us_per_tick": solve_us / n,
        "du_N": float(mpc["du_max"]),
        "t90_s": t90,
        "fallbacks": chain.fallbacks,
        "realtime_factor": seconds / wall,
        "fault": summary["fault_cause"],
    }


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", type=Path, help="write the rows as JSON")
    p.add_argument("--du", action="store_true", help="sweep the force change per MPC step instead of the period")


def run(args: argparse.Namespace) -> int:
    if args.du:
        rows = [run_one(10, f, du_N=du) for f in DU_LIMITS_N for du in DU_STEPS_N]
        print(f"{'F limit':>8}{'du/step':>9}{'peak disp':>11}{'rms disp':>10}{'t90':>8}")
        for r in rows:
            print(
                f"{r['force_N']:7.1f}N{r['du_N']:7.0f} N{r['peak_disp_mm']:9.2f}mm{r['rms_disp_mm']:8.2f}mm"
                f"{r['t90_s']:7.3f}s"
            )
    else:
        rows = [run_one(ms, f) for f in (250.0, 12.5) for ms in PERIODS_MS]
        _print_period_table(rows)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    return 0


def _print_period_table(rows: list[dict[str, float]]) -> None:
    print(f"{'F limit':>8}{'MPC dt':>8}{'horizon':>9}{'peak disp':>11}{'rms disp':>10}{'peak u_safe':>12}"
          f"{'max slack':>11}{'MPC us/tick':>12}")  # fmt: skip
    for r in rows:
        print(
            f"{r['force_N']:7.1f}N{r['period_ms']:6d}ms{r['horizon_s']:8.2f}s{r['peak_disp_mm']:9.2f}mm"
            f"{r['rms_disp_mm']:8.2f}mm{r['peak_u_safe_N']:11.2f}N{r['max_slack']:11.3g}{r['mpc_us_per_tick']:12.1f}"
        )

"""Sweep the two Exp 1 calibration levers on a plain loop (minutes, not the pilot's hour); print the figures.

    python scripts/calibrate_exp1_sweep.py [--protocol protocols/exp1.yaml] [--participants 14] [--seed 1]
                                           [--gain-scale 1.0 ...] [--cut 30 ...]

The levers: ``catch_gain`` of the simulated Exp 1 participant (every drawn gain times ``--gain-scale``; the drawn
median is in experiment/humans/population.py) and the normal|high cut of ``EXP1_CUTS_N``
(experiment/humans/responses.py). Per participant and condition the loop is the pilot's without the rig: the same
drawn participant and human (its random stream as ``phri pilot`` seeds it), the sim device and the protocol's pulse
task, the pulse driven as motor force (``pulse_drive: motor``); the answers come from ``respond_exp1`` with the
pilot's response stream. Printed per setting: max(|F_max|, |F_min|) of the participant-averaged horizontal force
trace of condition 1 (the paper's statistic), the same for velocity and the low-passed acceleration, the mean
position disturbance per condition and the rating counts (weak, normal, high, too high); a "too high" ends the
participant's session as in the protocol. It omits the device noise seeding and the recorder, so it is a
search tool: check a choice with ``scripts/calibrate_exp1.py`` (the real pilot and ``phri identify``).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from analysis.identify import acceleration  # noqa: E402
from experiment.devices.sim import SimDevice  # noqa: E402
from experiment.humans import responses  # noqa: E402
from experiment.humans.exp1 import Exp1Human  # noqa: E402
from experiment.humans.experience import summarize_exp1  # noqa: E402
from experiment.humans.population import draw_participant, participant_rng  # noqa: E402
from experiment.protocol.loader import load_protocol  # noqa: E402
from experiment.tasks.exp1 import PulseTask  # noqa: E402

DT = 0.001


def run_condition(proto, part, peak_N: float, cid: str, seed: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """(fx, vx, summary) of one condition: horizontal force (N) and velocity (m/s) traces at 1 kHz."""
    h = Exp1Human.from_participant(part, dt=DT, rng=participant_rng(seed, part.participant_id, "exp1", cid, "human"))
    s = proto.device.sim
    dev = SimDevice(human=h, force_noise_N=s.force_noise_N, pos_noise_m=s.pos_noise_m, vel_noise_mps=s.vel_noise_mps)
    dev.open()
    dev.enable()
    pu = proto.pulses
    task = PulseTask(peak_N, shape=pu.shape, pulse_s=pu.pulse_s, interval_s=pu.interval_s, jitter_s=0.0,
                     sequence=pu.directions, first_onset_s=pu.first_onset_s, settle_s=pu.settle_s)  # fmt: skip
    task.reset(0.0)
    h.reset()
    n = int(round(task.duration_s / DT))
    P, V, F = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2))
    r, u = np.zeros(2), np.zeros(2)
    for k in range(n):
        st = dev.read()
        task.step(st.t, st.p, st.v, r, u)
        dev.command(u[0], u[1])
        P[k], V[k], F[k] = st.p, st.v, st.f
    summ = summarize_exp1(P, F)
    summ["mean_disturbance_m"] = float(np.hypot(P[:, 0], P[:, 1]).mean())
    return F[:, 0].copy(), V[:, 0].copy(), summ


def figures(runs: dict, proto, seed: int, cut: float) -> str:
    """The figures of one cut over the runs {pid: {cid: (fx, vx, summary)}}."""
    cuts = responses.EXP1_CUTS_N
    responses.EXP1_CUTS_N = (cuts[0], cut, cuts[2])
    try:
        rated: dict[str, list[int]] = {}
        for pid, conds in runs.items():
            part, cfg = responses.simulated_participant(proto.simulated_participant, seed, pid)
            rated[pid] = []
            for cid, (_fx, _vx, summ) in conds.items():
                rng = participant_rng(seed, pid, proto.experiment, cid, "responses")
                rated[pid].append(responses.respond_exp1(summ, part, rng, cfg)["exp1_force_rating"]["force"])
                if rated[pid][-1] == 4:
                    break
    finally:
        responses.EXP1_CUTS_N = cuts
    out = []
    for j, c in enumerate(proto.conditions):
        have = [p for p in runs if len(rated[p]) > j]
        fx = np.mean([runs[p][c.id][0] for p in have], axis=0)
        vx = np.mean([runs[p][c.id][1] for p in have], axis=0)
        acc = acceleration(np.arange(len(vx)) * DT, vx)
        dist = 1e6 * np.mean([runs[p][c.id][2]["mean_disturbance_m"] for p in have])
        counts = [sum(rated[p][j] == k for p in have) for k in (1, 2, 3, 4)]
        out.append(f"c{c.id}: F {np.abs(fx).max():.2f} N v {np.abs(vx).max():.3f} a {np.abs(acc).max():.2f} "
                   f"d {dist:.0f} um ratings {counts}")  # fmt: skip
    return " | ".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--protocol", default=str(REPO / "protocols" / "exp1.yaml"))
    ap.add_argument("--participants", type=int, default=14)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--gain-scale", type=float, nargs="+", default=[1.0])
    ap.add_argument("--cut", type=float, nargs="+", default=[responses.EXP1_CUTS_N[1]])
    args = ap.parse_args(argv)
    proto = load_protocol(args.protocol)
    for scale in args.gain_scale:
        runs = {}
        for i in range(1, args.participants + 1):
            pid = f"P{i:02d}"
            part = draw_participant(args.seed, pid)
            part = replace(part, catch_gain=part.catch_gain * scale)
            runs[pid] = {c.id: run_condition(proto, part, c.peak_N, c.id, args.seed) for c in proto.conditions}
        for cut in args.cut:
            print(f"gain x{scale:g} cut {cut:g} N: {figures(runs, proto, args.seed, cut)}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

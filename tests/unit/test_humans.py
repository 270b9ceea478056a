"""Simulated participants: delay line, population draw, closed loop with the sim device, response model."""

from __future__ import annotations

import gc
import math
from dataclasses import replace

import numpy as np
import pytest

from experiment.devices.sim import SimDevice
from experiment.errors import UserError
from experiment.humans.arm import DelayLine, MotorNoise, saturate
from experiment.humans.exp1 import Exp1Human
from experiment.humans.exp2 import Exp2Human, min_jerk
from experiment.humans.experience import summarize_exp1, summarize_exp2
from experiment.humans.population import PARAMETER_NAMES, draw_participant, participant_rng
from experiment.humans.responses import (
    ResponseConfig,
    exp2_latents,
    respond_exp1,
    respond_exp2,
    simulated_participant,
)
from experiment.tasks.exp1 import PulseTask
from experiment.tasks.exp2 import TargetTask

DT = 0.001


# ---------------------------------------------------------------- machinery


def test_delay_line_returns_the_sample_delay_ago_and_wraps() -> None:
    line = DelayLine(0.1, DT, margin=4)
    assert line.size == 104
    v = np.zeros(2)
    for k in range(500):  # wraps the ring several times
        line.push(k * DT, np.array([k * 1.0, -k * 1.0]), v)
    i = line.delayed(499 * DT, 0.1)
    assert line.p[i][0] == 399.0 and line.p[i][1] == -399.0
    i0 = line.delayed(499 * DT, 0.0)
    assert line.p[i0][0] == 499.0
    # a repeated time overwrites instead of adding
    line.push(499 * DT, np.array([7.0, 7.0]), v)
    assert line.p[line.delayed(499 * DT, 0.0)][0] == 7.0
    assert line.p[line.delayed(499 * DT, 0.1)][0] == 399.0
    # while filling, the oldest sample is returned
    fresh = DelayLine(0.2, DT)
    fresh.push(0.0, np.array([1.0, 2.0]), v)
    fresh.push(DT, np.array([3.0, 4.0]), v)
    assert fresh.p[fresh.delayed(DT, 0.2)][0] == 1.0
    assert DelayLine(0.1).delayed(0.0, 0.1) == -1


def test_motor_noise_std_and_saturation() -> None:
    noise = MotorNoise(0.5, 0.05, DT, np.random.default_rng(3))
    out = np.zeros(2)
    xs = np.empty((60000, 2))
    for k in range(len(xs)):
        noise.next(out)
        xs[k] = out
    assert np.std(xs[5000:], axis=0) == pytest.approx([0.5, 0.5], rel=0.15)
    lag1 = np.corrcoef(xs[:-1, 0], xs[1:, 0])[0, 1]
    assert lag1 == pytest.approx(math.exp(-DT / 0.05), abs=0.01)  # low-pass, not white
    f = np.array([30.0, 40.0])
    saturate(f, 25.0)
    np.testing.assert_allclose(f, [15.0, 20.0])
    g = np.array([3.0, 4.0])
    saturate(g, 25.0)
    np.testing.assert_allclose(g, [3.0, 4.0])


def test_simulated_humans_pickle_mid_stream_and_continue_identically() -> None:
    """A simulated participant is sent to the RT process (pickled) with its noise stream mid-block: the copy
    must continue exactly as the original would."""
    import pickle

    for human in (Exp1Human(force_noise_N=0.4), Exp2Human()):
        noise = MotorNoise(0.5, 0.05, DT, np.random.default_rng(3))
        out = [0.0, 0.0]
        for _ in range(37):
            noise.next(out)
        twin = pickle.loads(pickle.dumps(noise))
        a, b = [0.0, 0.0], [0.0, 0.0]
        for _ in range(3000):  # across block refills
            noise.next(a)
            twin.next(b)
            assert a == b
        assert pickle.loads(pickle.dumps(human)) is not None


def test_population_is_deterministic_independent_and_in_range() -> None:
    a = draw_participant(1, "P07")
    assert a == draw_participant(1, "P07")
    assert a != draw_participant(1, "P08")
    assert a != draw_participant(2, "P07")
    parts = [draw_participant(5, f"P{i:02d}") for i in range(1, 61)]
    k = np.array([p.arm_stiffness_N_per_m for p in parts])
    delay = np.array([p.reaction_delay_s for p in parts])
    strength = np.array([p.strength_N for p in parts])
    assert k.min() >= 100 and k.max() <= 1000 and k.std() > 50
    assert delay.min() >= 0.10 and delay.max() <= 0.25 and delay.std() > 0.01
    assert strength.min() >= 20 and strength.max() <= 60 and strength.std() > 3
    for p in parts:  # the delayed active loop stays well below the arm's own stiffness (stability)
        assert p.correction_kp_N_per_m <= 0.4 * p.arm_stiffness_N_per_m + 1e-9
    r1 = participant_rng(1, "P07", "exp2", 3).random(4)
    np.testing.assert_array_equal(r1, participant_rng(1, "P07", "exp2", 3).random(4))
    assert not np.array_equal(r1, participant_rng(1, "P07", "exp2", 4).random(4))
    fixed = draw_participant(1, "P07", {"strength_N": 30.0})
    assert fixed.strength_N == 30.0 and fixed.arm_stiffness_N_per_m == a.arm_stiffness_N_per_m
    with pytest.raises(ValueError, match="strenght_N"):
        draw_participant(1, "P07", {"strenght_N": 30.0})
    assert "reaction_delay_s" in PARAMETER_NAMES


def test_simulated_participant_settings() -> None:
    part, cfg = simulated_participant({"missing_item_prob": 0.1, "strength_N": 35}, 1, "P02", where="p.yaml")
    assert cfg.missing_item_prob == 0.1 and part.strength_N == 35.0
    with pytest.raises(UserError, match=r"^p.yaml: simulated_participant.missing_item_prob"):
        simulated_participant({"missing_item_prob": 2.0}, 1, "P02", where="p.yaml")
    with pytest.raises(UserError, match=r"^p.yaml: simulated_participant.grip_N"):
        simulated_participant({"grip_N": 2.0}, 1, "P02", where="p.yaml")


# ---------------------------------------------------------------- Exp 1 human


def test_exp1_active_correction_starts_after_the_reaction_delay() -> None:
    h = Exp1Human(arm_stiffness_N_per_m=0.0, arm_damping_Ns_per_m=0.0, reaction_delay_s=0.15, force_noise_N=0.0)
    out = np.zeros(2)
    v = np.zeros(2)
    forces = []
    for k in range(600):
        t = k * DT
        p = np.array([0.01, 0.0]) if t >= 0.1 else np.zeros(2)
        h.force(t, p, v, out)
        forces.append(out[0])
    forces = np.array(forces)
    assert np.all(forces[:250] == 0.0)  # nothing until 0.1 s + 0.15 s
    assert forces[260] < 0.0  # then a restoring (negative) force builds up
    assert forces[-1] == pytest.approx(-200.0 * 0.01, rel=0.02)  # towards -K_c p


def run_exp1(
    human: Exp1Human | None, peak_N: float = 8.0, seed: int = 4, settle_s: float = 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """Pulses driven directly as motor force on the sim device; returns true positions and measured forces."""
    dev = SimDevice(human=human, seed=seed)
    dev.open()
    dev.enable()
    # settle_s after the last pulse: the participant's corrective push moves the handle too, give it time to settle
    task = PulseTask(peak_N=peak_N, pulse_s=0.3, interval_s=2.0, jitter_s=0.4, n_pulses=6, seed=seed, settle_s=settle_s)
    task.reset(0.0)
    r, u = np.zeros(2), np.zeros(2)
    ps, fs = [], []
    while not task.done:
        s = dev.read()
        assert task.step(s.t, s.p, s.v, r, u)
        dev.command(u[0], u[1])
        ps.append(dev.sim.state()[0])
        fs.append(s.f.copy())
    return np.array(ps), np.array(fs)


def test_exp1_human_keeps_the_handle_near_the_centre_under_pulses() -> None:
    part = draw_participant(1, "P03")
    human = Exp1Human.from_participant(part, rng=participant_rng(1, "P03", "human"))
    p, f = run_exp1(human)
    free, _ = run_exp1(None)
    r = np.hypot(p[:, 0], p[:, 1])
    r_free = np.hypot(free[:, 0], free[:, 1])
    assert r_free.max() > 0.1  # without a human the pulses push the free handle far away
    assert r.max() < 0.1  # the human keeps it within centimetres, well inside the 0.15 m workspace
    assert r[-300:].max() < 0.003  # and brings the handle back to the centre after the last pulse
    peak = np.hypot(f[:, 0], f[:, 1]).max()
    assert 2.0 * 8.0 < peak < part.strength_N + 0.5  # over-reacts (corrective push), within strength + sensor noise
    # without the corrective push the arm resists about the pulse force
    calm = Exp1Human.from_participant(replace(part, catch_gain=0.0), rng=participant_rng(1, "P03", "human"))
    p0, f0 = run_exp1(calm)
    assert 0.8 * 8.0 < np.hypot(f0[:, 0], f0[:, 1]).max() < 1.5 * 8.0
    assert np.hypot(p0[:, 0], p0[:, 1]).max() < 0.06


def test_exp1_stiffer_participant_is_disturbed_less() -> None:
    soft = Exp1Human(arm_stiffness_N_per_m=150.0, arm_damping_Ns_per_m=15.0, correction_kp_N_per_m=40.0)
    stiff = Exp1Human(arm_stiffness_N_per_m=900.0, arm_damping_Ns_per_m=36.0, correction_kp_N_per_m=200.0)
    ps, _ = run_exp1(soft)
    pk, _ = run_exp1(stiff)
    assert np.abs(pk).max() < 0.4 * np.abs(ps).max()


@pytest.mark.parametrize(
    ("seed", "pid"), [(3, "P01"), (3, "P02"), (3, "P05"), (3, "P09"), (3, "P11"), (3, "P14"), (7, "P33")]
)
def test_exp1_drawn_participants_are_stable(seed: int, pid: str) -> None:
    human = Exp1Human.from_participant(draw_participant(seed, pid), rng=participant_rng(seed, pid, "human"))
    # a push re-arms only after quiet holding, so the motion of one push never triggers the next: 4 s after the
    # last pulse nothing is left -- no sustained oscillation (seed 7 P33, G 10, used to answer its own overshoot
    # with ever larger pushes: 1.4 m/s after 8 s)
    p, _ = run_exp1(human, peak_N=12.0, settle_s=4.0)
    assert np.abs(p[-300:]).max() < 0.004
    speed = np.hypot(*np.diff(p[-1000:], axis=0).T) / DT
    assert speed.max() < 0.1  # m/s over the last second


def test_exp1_human_force_is_allocation_free() -> None:
    h = Exp1Human()
    p, v, out = np.array([0.01, -0.02]), np.array([0.1, 0.0]), np.zeros(2)
    for k in range(100):
        h.force(k * DT, p, v, out)
    gc.collect()
    gc.disable()
    try:
        before = gc.get_count()[0]
        for k in range(100, 3100):
            h.force(k * DT, p, v, out)
        grown = gc.get_count()[0] - before
    finally:
        gc.enable()
    # the motor noise refills its preallocated block every 1024 ticks (one tracked object each); nothing per tick
    assert grown <= 3000 // 1024 + 1, grown


# ---------------------------------------------------------------- Exp 2 human


def run_exp2(
    human: Exp2Human, task: TargetTask, hold_N: float | None = None, t_max: float = 120.0
) -> tuple[list, np.ndarray]:
    """Closed loop: ``hold_N`` None = the device applies no force; else a stiff centring spring saturated at
    ``hold_N`` (a stand-in for a robot holding the centre). Returns events and measured forces."""
    dev = SimDevice(human=human, seed=2)
    dev.open()
    dev.enable()
    task.reset(0.0)
    r, u = np.zeros(2), np.zeros(2)
    events, fs = [], []
    while not task.done and dev.sim.t < t_max:
        s = dev.read()
        task.step(s.t, s.p, s.v, r, u)
        events += task.drain_events()
        fs.append(s.f.copy())
        if hold_N is None:
            dev.command(0.0, 0.0)
        else:
            cx, cy = -3000.0 * s.p[0] - 150.0 * s.v[0], -3000.0 * s.p[1] - 150.0 * s.v[1]
            m = math.hypot(cx, cy)
            k = min(1.0, hold_N / m) if m > 0 else 1.0
            dev.command(cx * k, cy * k)
    return events, np.array(fs)


@pytest.mark.parametrize(("first", "direction"), [(0, 1), (5, -1)])
def test_exp2_human_hits_all_targets_in_order_without_resistance(first: int, direction: int) -> None:
    task = TargetTask(n_targets=8, radius_m=0.08, target_radius_m=0.015, first_target=first, direction=direction)
    part = draw_participant(1, "P04")
    human = Exp2Human.from_participant(part, task, rng=participant_rng(1, "P04", "human"))
    events, f = run_exp2(human, task)
    assert task.done and task.hits == 8 and task.misses == 0
    assert [e[3]["target"] for e in events if e[2] == "hit"] == task.order
    tth = [e[1] for e in events if e[2] == "hit"]
    assert all(part.reaction_delay_s < x < 2.0 for x in tth)  # not before perceiving it, and fast when free
    assert np.hypot(f[:, 0], f[:, 1]).max() <= part.strength_N + 0.5


def test_exp2_human_force_grows_with_resistance_and_is_bounded_by_strength() -> None:
    peaks, hits = [], []
    for hold in (6.25, 25.0, 250.0):
        task = TargetTask(n_targets=4, radius_m=0.08, first_target=1, direction=-1, timeout_s=4.0)
        human = Exp2Human(task, strength_N=40.0, force_noise_N=0.0)
        events, f = run_exp2(human, task, hold_N=hold)
        peaks.append(np.hypot(f[:, 0], f[:, 1]).max())
        hits.append(task.hits)
    assert peaks[0] < peaks[1] < peaks[2] <= 40.0 + 0.3  # + F/T sensor noise (0.05 N std)
    assert peaks[2] == pytest.approx(40.0, rel=0.01)  # pushing at full strength against a solid body
    assert hits[0] == 4 and hits[1] == 4 and hits[2] == 0  # 250 N cannot be overcome: every target times out


def test_exp2_unbound_human_holds_the_centre_and_bind_attaches() -> None:
    human = Exp2Human(None, force_noise_N=0.0)
    out = np.zeros(2)
    human.force(0.0, np.array([0.01, 0.0]), np.zeros(2), out)
    assert out[0] < 0.0 and out[1] == 0.0
    task = TargetTask(n_targets=4, first_target=2)
    human.bind(task)
    events, _ = run_exp2(human, task)
    assert task.hits == 4
    assert min_jerk(0.5) == pytest.approx(0.5) and min_jerk(-1.0) == 0.0 and min_jerk(2.0) == 1.0


# ---------------------------------------------------------------- summaries and responses


def test_summaries_from_a_known_trace() -> None:
    p = np.array([[0.0, 0.0], [0.003, 0.004], [0.0, -0.001]])
    f = np.array([[1.0, 0.0], [-6.0, 8.0], [0.0, 2.0]])
    s1 = summarize_exp1(p, f)
    assert s1["peak_force_N"] == pytest.approx(10.0)
    assert s1["peak_disturbance_m"] == pytest.approx(0.005)
    assert s1["rms_error_m"] == pytest.approx(math.sqrt((0.005**2 + 0.001**2) / 3))
    ev = [(0.0, 0.0, "target_onset", {}), (1.0, 0.8, "hit", {}), (2.0, 1.2, "hit", {}), (9.0, 6.0, "miss", {})]
    u = np.array([[0.0, 0.0], [-6.25, 3.0], [2.0, 6.25]])
    s2 = summarize_exp2(p, f, ev, u)
    assert (s2["hits"], s2["misses"]) == (2, 1) and s2["mean_time_to_hit_s"] == pytest.approx(1.0)
    assert s2["resist_force_N"] == pytest.approx(6.25)  # per axis, as the limit bounds it
    assert s2["peak_force_N"] == pytest.approx(10.0)
    none = summarize_exp2(p, f, [])
    assert math.isnan(none["mean_time_to_hit_s"]) and math.isnan(none["resist_force_N"])
    with pytest.raises(KeyError, match="resist_force_N"):
        respond_exp2({"hits": 1, "misses": 0}, draw_participant(1, "P01"), np.random.default_rng(0))
    with pytest.raises(ValueError, match="resist_force_N is NaN"):
        respond_exp2(none, draw_participant(1, "P01"), np.random.default_rng(0))


# robot's resisting force (N) and misses of 8 as the simulated humans meet them under the MPC at 6.25, 12.5,
# 25 and 250 N (at 250 N the robot resists with the participant's full strength and every target times out)
EXP2_CONDITIONS = {"a": (6.25, 0), "b": (12.5, 0), "c": (25.0, 0), "d": (45.0, 8)}


def exp2_means(n: int = 120, cfg: ResponseConfig | None = None) -> dict[str, np.ndarray]:
    out: dict[str, list] = {k: [] for k in EXP2_CONDITIONS}
    for i in range(1, n + 1):
        pid = f"P{i:03d}"
        part = draw_participant(11, pid)
        for c, (F, miss) in EXP2_CONDITIONS.items():
            a = respond_exp2(
                {"resist_force_N": F, "peak_force_N": 2 * F, "hits": 8 - miss, "misses": miss},
                part,
                participant_rng(11, pid, c),
                cfg,
            )
            g = a["godspeed_v"]
            vals = [
                g["anxious_relaxed"],
                g["agitated_calm"],
                g["quiescent_surprised"],
                a["comfort_continuum"]["comfort"],
            ]
            ps = math.nan if None in vals[:3] else (vals[0] + vals[1] + 6 - vals[2]) / 3
            out[c].append([math.nan if x is None else x for x in vals] + [ps])
    return {c: np.nanmean(np.array(v, float), axis=0) for c, v in out.items()}


def test_exp2_responses_fall_with_peak_force_like_the_paper() -> None:
    m = exp2_means()
    comfort = [m[c][3] for c in "abcd"]
    safety = [m[c][4] for c in "abcd"]
    assert comfort[0] > comfort[1] > comfort[2] > comfort[3]
    assert comfort[0] > 5 and comfort[3] < -60  # low comfortable, 250 N very uncomfortable (paper: 27, -80)
    assert abs(comfort[1]) < 20  # identified force near the comfort threshold (paper: -0.64)
    assert safety[0] > safety[2] > safety[3] and safety[1] > safety[3]
    assert safety[0] > 3.0 and safety[3] < 3.0  # paper: 3.46 .. 2.44
    surprised = [m[c][2] for c in "abcd"]
    assert surprised[1] == min(surprised)  # least surprise at the identified force (paper)
    assert surprised[3] == max(surprised)


def test_exp2_answers_are_in_range_and_individual() -> None:
    rng = np.random.default_rng(0)
    seen = set()
    for i in range(1, 30):
        part = draw_participant(2, f"P{i:02d}")
        a = respond_exp2({"resist_force_N": 12.5, "hits": 8, "misses": 0}, part, rng)
        for v in a["godspeed_v"].values():
            assert v is None or (isinstance(v, int) and 1 <= v <= 5)
        c = a["comfort_continuum"]["comfort"]
        assert isinstance(c, int) and -100 <= c <= 100
        seen.add(c)
    assert len(seen) > 15  # individual variability
    # same participant, same experience: latents identical; answers differ only through the rng
    part = draw_participant(2, "P01")
    lat = exp2_latents({"resist_force_N": 12.0, "hits": 8, "misses": 0}, part)
    assert lat == exp2_latents({"resist_force_N": 12.0, "hits": 8, "misses": 0}, part)
    assert lat["comfort"] > exp2_latents({"resist_force_N": 12.0, "hits": 4, "misses": 4}, part)["comfort"]


def test_missing_answers_follow_the_configured_probability() -> None:
    part = draw_participant(1, "P01")
    s = {"resist_force_N": 12.0, "hits": 8, "misses": 0}
    none = respond_exp2(s, part, np.random.default_rng(1), ResponseConfig(missing_item_prob=0.0))
    assert None not in none["godspeed_v"].values() and none["comfort_continuum"]["comfort"] is not None
    allm = respond_exp2(
        s, part, np.random.default_rng(1), ResponseConfig(missing_item_prob=1.0, missing_comfort_prob=1.0)
    )
    assert set(allm["godspeed_v"].values()) == {None} and allm["comfort_continuum"]["comfort"] is None
    rng = np.random.default_rng(5)
    cfg = ResponseConfig(missing_item_prob=0.1)
    n_missing = sum(v is None for _ in range(500) for v in respond_exp2(s, part, rng, cfg)["godspeed_v"].values())
    assert 100 < n_missing < 200  # 10 % of 1500 items
    e1 = respond_exp1(
        {"peak_force_N": 9.0, "peak_disturbance_m": 0.01}, part, rng, ResponseConfig(missing_force_prob=1)
    )
    assert e1 == {"exp1_force_rating": {"force": None}}
    with pytest.raises(ValueError, match="missing_item_prob"):
        ResponseConfig(missing_item_prob=-0.1)


#: pulse (N) -> (median peak force N, mean peak disturbance m) of the calibrated closed-loop Exp 1 humans
EXP1_PEAKS = {4: (20.1, 0.0255), 8: (37.8, 0.0465), 12: (45.1, 0.0631)}


def test_exp1_rating_rises_with_force_and_most_rate_8N_high() -> None:
    """Peak forces and disturbances as the simulated Exp 1 humans produce them at 4, 8, 12 N pulses."""
    dist = {4: [], 8: [], 12: []}
    for i in range(1, 151):
        pid = f"P{i:03d}"
        part = draw_participant(9, pid)
        for peak in (4, 8, 12):
            rng = participant_rng(9, pid, peak)
            # the closed-loop Exp 1 humans' median peak force and mean peak disturbance (their corrective push makes
            # the force 4-5 x the pulse; phri pilot protocols/exp1.yaml --participants 14 --seed 1)
            s = {"peak_force_N": EXP1_PEAKS[peak][0], "peak_disturbance_m": EXP1_PEAKS[peak][1]}
            dist[peak].append(respond_exp1(s, part, rng)["exp1_force_rating"]["force"])
    means = [np.mean(dist[k]) for k in (4, 8, 12)]
    assert means[0] < means[1] < means[2]
    share_high_8 = np.mean(np.array(dist[8]) == 3)
    assert 0.5 < share_high_8 < 0.8  # paper: 64 % rated condition 2 "high"
    assert np.mean(np.array(dist[4]) <= 2) > 0.7  # 4 N mostly weak / normal
    big = respond_exp1({"peak_force_N": 5.0, "peak_disturbance_m": 0.2}, part, np.random.default_rng(0))
    assert big["exp1_force_rating"]["force"] == 4  # not controllable


def test_exp2_human_under_the_mpc_chain_and_responses_follow() -> None:
    """Closed loop with the real controller chain (MPC, admittance, position loop) in virtual time."""
    from experiment.control.chain import ControlChain
    from experiment.rt.clock import VirtualClock
    from experiment.rt.recorder import COL, Recorder
    from experiment.rt.rig import Rig

    part = draw_participant(1, "P05")
    answers = {}
    for limit in (6.25, 250.0):
        task = TargetTask(n_targets=4, radius_m=0.06, target_radius_m=0.0075, centre_radius_m=0.006, timeout_s=3.0)
        human = Exp2Human.from_participant(part, task, rng=participant_rng(1, "P05", "human"))
        dev = SimDevice(human=human, seed=1)
        dev.open()
        core = Rig(device=dev, chain=ControlChain()).core
        rec = Recorder(None)
        core.start_condition(task, rec, 0, {"force_N": limit, "velocity_mps": 0.6})
        clock = VirtualClock(DT)
        clock.start()
        events = []
        while not task.done and clock.tick < 30000:
            clock.wait()
            core.tick(clock.t, clock.tick, 0.0)
            events += task.drain_events()
        core.end_condition()
        a = rec.array()  # the recorded measured position, force and u_safe of every tick
        cols = [[COL[f"{q}x"], COL[f"{q}y"]] for q in ("p", "f", "us")]
        s = summarize_exp2(a[:, cols[0]], a[:, cols[1]], events, a[:, cols[2]])
        if limit == 6.25:
            assert s["hits"] == 4 and s["resist_force_N"] == pytest.approx(6.25, rel=0.02)
        else:
            assert s["misses"] == 4 and s["resist_force_N"] > 25.0  # a solid body: pushing at full strength
        assert s["peak_force_N"] <= part.strength_N + 0.5
        answers[limit] = exp2_latents(s, part)
    assert answers[6.25]["comfort"] > answers[250.0]["comfort"] + 80
    assert answers[6.25]["anxious_relaxed"] > answers[250.0]["anxious_relaxed"]

"""Experiment tasks: Exp 1 pulse schedule and shapes, Exp 2 target game logic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiment.errors import UserError
from experiment.rt.shared_state import FIELDS, INDEX
from experiment.tasks.base import FEEDBACK_HIT, FEEDBACK_MISS, make_task
from experiment.tasks.exp1 import PulseTask
from experiment.tasks.exp2 import TargetTask

DT = 0.001


def run_pulses(task: PulseTask, t0: float = 0.0) -> tuple[np.ndarray, np.ndarray, list]:
    """Step a pulse task to the end at 1 kHz; returns times, override forces and all events."""
    task.reset(t0)
    r, u = np.zeros(2), np.zeros(2)
    p = v = np.zeros(2)
    ts, us, events = [], [], []
    k = 0
    while not task.done:
        t = t0 + k * DT
        assert task.step(t, p, v, r, u) is True
        assert r[0] == 0.0 and r[1] == 0.0
        ts.append(t)
        us.append(u.copy())
        events += task.drain_events()
        k += 1
    return np.array(ts), np.array(us), events


# ---------------------------------------------------------------- Exp 1


def test_pulse_schedule_jitter_bounds_and_reproducibility() -> None:
    a = PulseTask(peak_N=8.0, pulse_s=0.3, interval_s=3.0, jitter_s=0.5, n_pulses=12, seed=42)
    b = PulseTask(peak_N=8.0, pulse_s=0.3, interval_s=3.0, jitter_s=0.5, n_pulses=12, seed=42)
    c = PulseTask(peak_N=8.0, pulse_s=0.3, interval_s=3.0, jitter_s=0.5, n_pulses=12, seed=43)
    nominal = 3.0 + 3.0 * np.arange(12)
    assert np.all(np.abs(a.onsets - nominal) <= 0.5)
    assert np.std(a.onsets - nominal) > 0.05  # the jitter is really there
    np.testing.assert_array_equal(a.onsets, b.onsets)
    assert a.sequence == b.sequence
    assert not np.allclose(a.onsets, c.onsets)
    assert a.sequence != c.sequence or not np.allclose(a.onsets, c.onsets)
    # balanced directions: each of the 4 used 3 times, and not in a fixed cycle
    assert sorted(a.sequence) == sorted(["+x", "-x", "+y", "-y"] * 3)
    seqs = {tuple(PulseTask(peak_N=4.0, n_pulses=8, seed=s).sequence) for s in range(10)}
    assert len(seqs) > 5


def test_pulse_forces_onsets_peak_and_events() -> None:
    task = PulseTask(peak_N=12.0, shape="half_sine", pulse_s=0.2, interval_s=1.0, jitter_s=0.2, n_pulses=6, seed=5)
    t0 = 10.0
    ts, us, events = run_pulses(task, t0)
    assert [e[2] for e in events] == ["pulse"] * 6
    for k, (onset, dur, _kind, det) in enumerate(events):
        assert onset == pytest.approx(t0 + task.onsets[k])
        assert dur == pytest.approx(0.2)
        assert det["index"] == k and det["peak_N"] == 12.0
        axis = 0 if det["axis"] == "x" else 1
        assert task.sequence[k] == ("+" if det["direction"] > 0 else "-") + det["axis"]
        inside = (ts >= onset) & (ts < onset + 0.2)
        f = us[inside, axis]
        assert np.all(np.sign(f[f != 0]) == det["direction"])
        assert np.max(np.abs(f)) == pytest.approx(12.0, rel=1e-3)  # reaches the peak (at mid-pulse)
        assert np.all(us[inside, 1 - axis] == 0.0)  # one axis at a time
        mid = np.argmin(np.abs(ts - (onset + 0.1)))
        assert abs(us[mid, axis]) == pytest.approx(12.0, rel=1e-3)
    # zero between pulses
    any_pulse = np.zeros(len(ts), bool)
    for onset, *_ in events:
        any_pulse |= (ts >= onset) & (ts < onset + 0.2)
    assert np.all(us[~any_pulse] == 0.0)
    # done exactly at the declared duration (last pulse end + settle)
    assert ts[-1] - t0 == pytest.approx(task.duration_s, abs=DT)
    assert task.duration_s == pytest.approx(task.onsets[-1] + 0.2 + 1.0)


def test_trapezoid_and_raised_cosine_shapes() -> None:
    trap = PulseTask(peak_N=4.0, shape="trapezoid", pulse_s=0.4, ramp_s=0.1, interval_s=1.0, jitter_s=0.0, n_pulses=1)
    assert trap.shape_value(0.05 / 0.4) == pytest.approx(0.5)
    assert trap.shape_value(0.2 / 0.4) == 1.0
    assert trap.shape_value(0.35 / 0.4) == pytest.approx(0.5)
    ts, us, _ = run_pulses(trap)
    f = np.abs(us).max(axis=1)
    flat = (ts >= 1.1) & (ts < 1.3)
    assert np.all(f[flat] == pytest.approx(4.0))
    rc = PulseTask(peak_N=4.0, shape="raised_cosine", pulse_s=0.4, interval_s=1.0, jitter_s=0.0, n_pulses=1)
    assert rc.shape_value(0.5) == pytest.approx(1.0)
    assert rc.shape_value(0.25) == pytest.approx(0.5)
    assert rc.shape_value(1.0) == 0.0 and rc.shape_value(-0.1) == 0.0


def test_explicit_sequence_and_duration() -> None:
    task = PulseTask(peak_N=4.0, sequence=["+y", "-x", "+x"], interval_s=2.0, jitter_s=0.0, duration_s=10.0)
    assert task.n_pulses == 3 and task.duration_s == 10.0
    _, _, events = run_pulses(task)
    assert [(e[3]["axis"], e[3]["direction"]) for e in events] == [("y", 1), ("x", -1), ("x", 1)]
    fitted = PulseTask(peak_N=4.0, interval_s=2.0, jitter_s=0.5, pulse_s=0.3, duration_s=20.0, seed=1)
    assert fitted.onsets[-1] + 0.3 <= 20.0
    assert fitted.n_pulses == 9  # floor((20 - 2 - 0.5 - 0.3) / 2) + 1


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"peak_N": -1.0, "n_pulses": 4}, "peak_N"),
        ({"peak_N": 4.0, "n_pulses": 4, "shape": "square"}, "shape"),
        ({"peak_N": 4.0, "n_pulses": 4, "interval_s": 1.0, "jitter_s": 0.4, "pulse_s": 0.3}, "interval_s"),
        ({"peak_N": 4.0, "sequence": ["+x", "up"]}, "sequence[1]"),
        ({"peak_N": 4.0, "sequence": ["+x"], "n_pulses": 2}, "n_pulses"),
        ({"peak_N": 4.0, "n_pulses": 10, "duration_s": 5.0}, "duration_s"),
        ({"peak_N": 4.0}, "n_pulses"),
    ],
)
def test_pulse_task_rejects_bad_parameters(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field.replace("[", r"\[")):
        PulseTask(**kwargs)
    with pytest.raises(UserError, match=r"^protocols/exp1.yaml:7: conditions\[1\]: " + field.replace("[", r"\[")):
        make_task("exp1", kwargs, seed=1, where="protocols/exp1.yaml:7: conditions[1]")


def test_make_task_builds_both_and_rejects_unknown() -> None:
    t1 = make_task("exp1", {"peak_N": 8.0, "n_pulses": 4}, seed=3)
    assert isinstance(t1, PulseTask)
    assert t1.onsets.tolist() == PulseTask(peak_N=8.0, n_pulses=4, seed=3).onsets.tolist()
    assert isinstance(make_task("exp2", {"n_targets": 6, "direction": -1}), TargetTask)
    with pytest.raises(UserError, match="unexpected keyword"):
        make_task("exp2", {"n_targetz": 6}, where="p.yaml")
    with pytest.raises(UserError, match="unknown task"):
        make_task("exp3", {}, where="p.yaml")


# ---------------------------------------------------------------- Exp 2


def test_target_geometry_and_order() -> None:
    task = TargetTask(n_targets=8, radius_m=0.1, first_target=6, direction=1)
    np.testing.assert_allclose(task.target_xy[0], [0.1, 0.0], atol=1e-15)
    np.testing.assert_allclose(task.target_xy[2], [0.0, 0.1], atol=1e-15)  # counter-clockwise positive
    assert task.order == [6, 7, 0, 1, 2, 3, 4, 5]
    cw = TargetTask(n_targets=8, radius_m=0.1, first_target=2, direction=-1)
    assert cw.order == [2, 1, 0, 7, 6, 5, 4, 3]


class Driver:
    """Feeds a TargetTask a scripted position at 1 kHz and collects events."""

    def __init__(self, task: TargetTask) -> None:
        self.task = task
        self.t = 0.0
        self.r, self.u, self.v = np.zeros(2), np.zeros(2), np.zeros(2)
        self.events: list = []
        task.reset(0.0)

    def hold(self, p: tuple[float, float], seconds: float) -> None:
        pa = np.array(p, float)
        for _ in range(int(round(seconds / DT))):
            assert self.task.step(self.t, pa, self.v, self.r, self.u) is False
            assert not self.u.any() and not self.r.any()
            self.events += self.task.drain_events()
            self.t += DT


def test_hit_detection_times_and_feedback() -> None:
    task = TargetTask(n_targets=4, radius_m=0.08, target_radius_m=0.015, centre_radius_m=0.01, first_target=1)
    d = Driver(task)
    d.hold((0.0, 0.0), 0.1)
    assert task.current_target == 1
    assert d.events[0][2] == "target_onset" and d.events[0][3]["target"] == 1 and d.events[0][0] == 0.0
    d.hold((0.0, 0.05), 0.5)  # towards target 1 at +y, not yet inside
    assert task.current_target == 1 and task.hits == 0
    d.hold((0.0, 0.0651), 0.01)  # inside: 0.08 - 0.0651 < 0.015
    hit = [e for e in d.events if e[2] == "hit"]
    assert len(hit) == 1
    onset, dur, _, det = hit[0]
    assert det["target"] == 1 and det["order"] == 0
    assert dur == pytest.approx(0.6, abs=2 * DT) and det["time_to_hit_s"] == dur
    assert task.feedback == FEEDBACK_HIT and task.feedback_t == pytest.approx(onset)
    assert task.current_target == -1  # back to the centre before the next target
    a = np.zeros(len(FIELDS))
    task.publish(a, INDEX)
    assert a[INDEX["target"]] == -1 and a[INDEX["targets_done"]] == 1 and a[INDEX["n_targets"]] == 4
    assert a[INDEX["feedback"]] == FEEDBACK_HIT
    d.hold((0.0, 0.06), 1.0)  # stays outside the centre: no new target
    assert task.current_target == -1
    d.hold((0.005, 0.0), 0.01)
    assert task.current_target == 2
    task.publish(a, INDEX)
    assert a[INDEX["target"]] == 2


def test_ccw_and_cw_sequences_and_done() -> None:
    for direction, first in ((1, 3), (-1, 0)):
        task = TargetTask(n_targets=6, radius_m=0.08, first_target=first, direction=direction, timeout_s=2.0)
        d = Driver(task)
        while not task.done:
            d.hold((0.0, 0.0), 0.05)
            k = task.current_target
            d.hold(tuple(task.target_xy[k]), 0.05)
        hits = [e[3]["target"] for e in d.events if e[2] == "hit"]
        assert hits == [(first + direction * j) % 6 for j in range(6)]
        assert task.hits == 6 and task.misses == 0 and task.targets_done == 6
        onsets = [e[3]["target"] for e in d.events if e[2] == "target_onset"]
        assert onsets == hits


def test_timeout_is_a_miss_and_target_never_returns() -> None:
    task = TargetTask(n_targets=4, first_target=0, timeout_s=1.5)
    d = Driver(task)
    d.hold((0.0, 0.0), 1.6)  # never moves: target 0 times out
    miss = [e for e in d.events if e[2] == "miss"]
    assert len(miss) == 1 and miss[0][3]["target"] == 0
    assert miss[0][1] == pytest.approx(1.5, abs=DT)
    assert miss[0][3]["min_distance_m"] == pytest.approx(0.08)
    assert task.feedback == FEEDBACK_MISS
    assert task.current_target == 1  # already in the centre: the next one is shown at once
    d.hold(tuple(task.target_xy[0]), 0.1)  # entering the missed target does nothing
    assert task.hits == 0
    d.hold((0.0, 0.0), 10.0)
    assert task.done and task.misses == 4 and task.hits == 0
    assert [r[1] for r in task.results] == [False] * 4


def test_must_start_in_centre_and_no_return_mode() -> None:
    task = TargetTask(n_targets=4, first_target=0, return_to_centre=False)
    d = Driver(task)
    d.hold((0.03, 0.0), 0.5)  # outside the centre circle: nothing shown yet
    assert task.current_target == -1 and d.events == []
    d.hold((0.0, 0.0), 0.01)
    assert task.current_target == 0
    d.hold(tuple(task.target_xy[0]), 0.01)
    assert task.current_target == 1  # next target at once, no return needed
    d.hold(tuple(task.target_xy[1]), 0.01)
    assert task.current_target == 2 and task.hits == 2


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"n_targets": 1}, "n_targets"),
        ({"radius_m": 0.02, "target_radius_m": 0.015, "centre_radius_m": 0.01}, "target_radius_m"),
        ({"n_targets": 40, "radius_m": 0.08, "target_radius_m": 0.015}, "target_radius_m"),
        ({"first_target": 8}, "first_target"),
        ({"direction": 0}, "direction"),
        ({"timeout_s": 0.0}, "timeout_s"),
    ],
)
def test_target_task_rejects_bad_geometry(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        TargetTask(**kwargs)


def test_target_angles_in_events() -> None:
    task = TargetTask(n_targets=8, first_target=3)
    d = Driver(task)
    d.hold((0.0, 0.0), 0.01)
    det = d.events[0][3]
    assert det["angle_rad"] == pytest.approx(3 * math.pi / 4)
    assert (det["x_m"], det["y_m"]) == pytest.approx(tuple(task.target_xy[3]))

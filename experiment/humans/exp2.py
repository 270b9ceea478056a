"""Simulated Exp 2 participant: reach the targets of a :class:`~experiment.tasks.exp2.TargetTask` in order.

Equilibrium-point model of the reaching arm (per axis, SI units):

    f = K_r (x_eq(t) - p) - D_r v + e(t) u + noise,    |f| <= strength_N

* ``x_eq`` is the hand's equilibrium point; when the participant *perceives* a new goal (the task's current
  target, or the centre while none is shown) -- ``reaction_delay_s`` after the task changed it -- ``x_eq``
  moves from where it is to the goal along a minimum-jerk path of ``movement_time_s``.
* ``K_r``, ``D_r`` are the arm's stiffness and damping while reaching (``reach_kp_N_per_m``,
  ``reach_kd_Ns_per_m``).
* ``e(t) u`` is extra effort when stuck: once the reach is over and the (delayed) handle is still outside the
  target, the participant pushes along the unit vector ``u`` towards the target, with
  ``de/dt = effort_rate_per_s * strength_N * clip(1 - v_u / v_want, -1, 1)`` (times ``EASE_FACTOR`` when
  negative), ``0 <= e <= strength`` (``v_u`` the delayed handle speed towards the target): the push grows while
  the handle does not progress at the wanted speed ``v_want`` (``push_speed_mps`` ~0.1 m/s, falling linearly to
  0 within ``APPROACH_M`` of the target) and eases off faster when it moves faster, so a participant does not
  fling the handle past the target and around the workspace when the robot gives way; a new goal resets it.
* The total force is bounded by the participant's strength; motor noise as in :mod:`experiment.humans.arm`.

The human reads the task's ``current_target`` and ``target_xy`` (what the screen shows) on every call; in the
loop that is the state the task published on the previous tick. The human must see the *same* task object the
loop steps: a human built in another process (or before the task) is attached with ``bind(task)``; unbound it
holds the handle at the centre.
"""

from __future__ import annotations

import math
from collections.abc import MutableSequence, Sequence

import numpy as np

from experiment.humans.arm import DelayLine, MotorNoise, saturate
from experiment.humans.population import Participant
from experiment.tasks.exp2 import TargetTask

APPROACH_M = 0.02  # distance to the target below which the wanted approach speed falls off linearly (m)
EASE_FACTOR = 5.0  # easing off the extra push is this many times faster than building it up


def min_jerk(s: float) -> float:
    """Minimum-jerk position profile 0..1 over normalised time ``s`` (clipped to [0, 1])."""
    if s <= 0.0:
        return 0.0
    if s >= 1.0:
        return 1.0
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class Exp2Human:
    """Implements :class:`experiment.devices.base.Human` for the target game."""

    def __init__(
        self,
        task: TargetTask | None = None,
        reach_kp_N_per_m: float = 260.0,
        reach_kd_Ns_per_m: float = 28.0,
        reaction_delay_s: float = 0.17,
        movement_time_s: float = 0.55,
        strength_N: float = 40.0,
        effort_rate_per_s: float = 0.7,
        push_speed_mps: float = 0.1,
        force_noise_N: float = 0.12,
        dt: float = 0.001,
        rng: np.random.Generator | None = None,
    ) -> None:
        for name, val in (
            ("reach_kp_N_per_m", reach_kp_N_per_m),
            ("reach_kd_Ns_per_m", reach_kd_Ns_per_m),
            ("reaction_delay_s", reaction_delay_s),
            ("strength_N", strength_N),
            ("effort_rate_per_s", effort_rate_per_s),
            ("force_noise_N", force_noise_N),
        ):
            if not (math.isfinite(val) and val >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {val}")
        if not push_speed_mps > 0:
            raise ValueError(f"push_speed_mps must be > 0 m/s, got {push_speed_mps}")
        if not movement_time_s > 0:
            raise ValueError(f"movement_time_s must be > 0 s, got {movement_time_s}")
        self.task = task
        self.kp = float(reach_kp_N_per_m)
        self.kd = float(reach_kd_Ns_per_m)
        self.delay_s = float(reaction_delay_s)
        self.mt = float(movement_time_s)
        self.strength_N = float(strength_N)
        self.effort_rate = float(effort_rate_per_s)
        self.push_speed_mps = float(push_speed_mps)
        self.dt = float(dt)
        rng = rng if rng is not None else np.random.default_rng(0)
        self.line = DelayLine(self.delay_s, dt)
        self.noise = MotorNoise(force_noise_N, 0.05, dt, rng)
        self._n = [0.0, 0.0]  # this tick's motor noise (N)
        self.x_eq = [0.0, 0.0]  # current equilibrium point (m)
        self._from = [0.0, 0.0]  # start of the current reach (m)
        self._goal = [0.0, 0.0]  # goal of the current reach (m)
        self.reset()

    def bind(self, task: TargetTask | None) -> None:
        """Play ``task`` (the object the loop steps) from now on; resets the human."""
        self.task = task
        self.reset()

    @classmethod
    def from_participant(
        cls,
        part: Participant,
        task: TargetTask | None = None,
        dt: float = 0.001,
        rng: np.random.Generator | None = None,
    ):
        """The Exp 2 human of a drawn participant, playing ``task``."""
        return cls(
            task,
            reach_kp_N_per_m=part.reach_kp_N_per_m,
            reach_kd_Ns_per_m=part.reach_kd_Ns_per_m,
            reaction_delay_s=part.reaction_delay_s,
            movement_time_s=part.movement_time_s,
            strength_N=part.strength_N,
            effort_rate_per_s=part.effort_rate_per_s,
            force_noise_N=part.force_noise_N,
            dt=dt,
            rng=rng,
        )

    def reset(self) -> None:
        """Hand at rest in the centre, nothing perceived yet (start of a condition)."""
        self.line.clear()
        for a in (self.noise.state, self.x_eq, self._from, self._goal):
            a[0] = a[1] = 0.0
        self._seen = -1  # target index last shown by the task
        self._seen_t = -math.inf  # when it changed
        self._acting = -1  # target index the current reach goes to (-1 = centre)
        self._t_move = -math.inf  # start of the current reach (s)
        self.effort_N = 0.0
        self._t_last = -math.inf

    def _start_reach(self, t: float, k: int) -> None:
        self._acting = k
        self._t_move = t
        self._from[0] = self.x_eq[0]
        self._from[1] = self.x_eq[1]
        if k >= 0 and self.task is not None:
            self._goal[0] = float(self.task.target_xy[k, 0])
            self._goal[1] = float(self.task.target_xy[k, 1])
        else:
            self._goal[0] = 0.0
            self._goal[1] = 0.0
        self.effort_N = 0.0

    def force(self, t: float, p: Sequence[float], v: Sequence[float], out: MutableSequence[float]) -> None:
        # plain floats throughout (numpy item arithmetic on 2-element arrays costs several times more; same IEEE
        # operations in the same order, so the results are identical); min/max of two floats are spelled out as
        # conditionals that pick the same argument the builtins would (they cost ~10x more)
        t_last = self._t_last
        new_tick = t > t_last
        if t_last == -math.inf:
            h = self.dt
        else:
            h = t - t_last
            h = 0.0 if 0.0 > h else h  # max(h, 0.0)
        line = self.line
        line.push(t, p, v)
        task = self.task
        shown = task.current_target if task is not None else -1
        if shown != self._seen:
            self._seen = shown
            self._seen_t = t
        if self._seen != self._acting and t - self._seen_t >= self.delay_s - 1e-9:
            self._start_reach(t, self._seen)
        s = min_jerk((t - self._t_move) / self.mt)
        g, f0, xe = self._goal, self._from, self.x_eq
        g0, g1, f00, f01 = g[0], g[1], f0[0], f0[1]
        xe0 = f00 + s * (g0 - f00)
        xe1 = f01 + s * (g1 - f01)
        xe[0] = xe0
        xe[1] = xe1
        ux = uy = 0.0
        if self._acting >= 0 and t - self._t_move >= self.mt:
            i = line.delayed(t, self.delay_s)
            lp = line.p[i]
            dx = g0 - lp[0]
            dy = g1 - lp[1]
            d = math.hypot(dx, dy)
            if task is not None and d > task.target_radius_m and d > 0.0:
                ux, uy = dx / d, dy / d
                if new_tick:
                    # progress deficit: +1 when stuck, 0 at the wanted speed, < 0 (ease off) when faster; the
                    # wanted speed falls to zero as the handle nears the target (APPROACH_M), and easing off is
                    # EASE_FACTOR times faster than pushing harder, so the push does not fling the handle past it
                    lv = line.v[i]
                    toward = ux * lv[0] + uy * lv[1]
                    near = d / APPROACH_M
                    want = self.push_speed_mps * (near if near < 1.0 else 1.0)  # min(1.0, near)
                    if want > 0.0:
                        deficit = 1.0 - toward / want
                        deficit = deficit if deficit > -1.0 else -1.0  # max(-1.0, .)
                        deficit = deficit if deficit < 1.0 else 1.0  # min(1.0, .)
                    else:
                        deficit = -1.0
                    rate = self.effort_rate * self.strength_N * (EASE_FACTOR if deficit < 0.0 else 1.0)
                    e = self.effort_N + deficit * rate * h
                    e = 0.0 if 0.0 > e else e  # max(e, 0.0)
                    smax = self.strength_N
                    self.effort_N = smax if smax < e else e  # min(., strength_N)
        n = self._n
        if new_tick:
            self.noise.next(n)
            self._t_last = t
        e = self.effort_N
        kp, kd = self.kp, self.kd
        out[0] = kp * (xe0 - float(p[0])) - kd * float(v[0]) + e * ux + n[0]
        out[1] = kp * (xe1 - float(p[1])) - kd * float(v[1]) + e * uy + n[1]
        saturate(out, self.strength_N)

"""Experiment 2 (paper Sec. V.C, Fig. 10): the target-circle game.

Geometry and conventions: ``n_targets`` target circles of radius ``target_radius_m`` sit on a circle of radius
``radius_m`` around the workspace centre (0, 0); target ``k`` is at angle ``2 pi k / n`` measured from +x towards
+y (target 0 at +x, counter-clockwise positive, x to the participant's right, y away from the participant / up
on the screen). From ``first_target`` the participant hits every target once in order: ``direction = +1``
counter-clockwise (k, k+1, ...), ``-1`` clockwise (k, k-1, ...), indices modulo n.

Trial logic (state machine, evaluated once per tick on the measured handle position):

1. *Wait for the centre*: no target is shown (``current_target = -1``) until the handle is inside the centre
   circle (radius ``centre_radius_m``). At the start of a condition the handle must start there.
2. *Target shown*: the next target in the order appears (event ``target_onset``) and its timer starts.
   A **hit** is the handle entering the target circle (distance to its centre <= ``target_radius_m``; the
   geometry is validated so the handle cannot already be inside at onset); event ``hit`` with the time to hit.
   If ``timeout_s`` passes first the target is a **miss** (event ``miss``). Either way the target is finished
   and never comes back ("only allowed to try and hit each target once").
3. With ``return_to_centre=True`` (the default) the game goes back to 1, so every target is a centre-out push
   "into the indicated direction" against a robot that holds the centre; with ``False`` the next target is
   shown at once ("hit all targets one after each other").

``done`` becomes True when all n targets are finished. The MPC reference ``r_out`` is always the centre (the
robot's own task is to hold the handle in the middle); ``step`` never overrides the MPC output.
"""

from __future__ import annotations

import math
from collections.abc import MutableSequence

import numpy as np

from experiment.tasks.base import FEEDBACK_HIT, FEEDBACK_MISS, FEEDBACK_NONE, Task

_WAIT, _ACTIVE, _DONE = 0, 1, 2


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ValueError(msg)


class TargetTask(Task):
    """The Exp 2 game. Lengths in m, times in s.

    Args:
        n_targets: number of targets on the circle (>= 2).
        radius_m: radius of the circle the target centres lie on.
        target_radius_m: radius of each target circle.
        centre_radius_m: radius of the centre (start) circle.
        first_target: index of the first target (0..n-1).
        direction: +1 counter-clockwise, -1 clockwise.
        timeout_s: time a target stays shown before it counts as a miss.
        return_to_centre: require the handle back in the centre circle before the next target appears.
    """

    def __init__(
        self,
        n_targets: int = 8,
        radius_m: float = 0.08,
        target_radius_m: float = 0.015,
        centre_radius_m: float = 0.01,
        first_target: int = 0,
        direction: int = 1,
        timeout_s: float = 6.0,
        return_to_centre: bool = True,
    ) -> None:
        super().__init__()
        _check(int(n_targets) == n_targets and n_targets >= 2, f"n_targets: must be an integer >= 2, got {n_targets}")
        n = int(n_targets)
        _check(radius_m > 0, f"radius_m: must be > 0 m, got {radius_m}")
        _check(target_radius_m > 0, f"target_radius_m: must be > 0 m, got {target_radius_m}")
        _check(centre_radius_m > 0, f"centre_radius_m: must be > 0 m, got {centre_radius_m}")
        _check(
            radius_m - target_radius_m > centre_radius_m,
            f"target_radius_m: targets overlap the centre circle (radius_m - target_radius_m = "
            f"{radius_m - target_radius_m:g} m must exceed centre_radius_m = {centre_radius_m:g} m)",
        )
        _check(
            2.0 * radius_m * math.sin(math.pi / n) > 2.0 * target_radius_m,
            f"target_radius_m: neighbouring targets overlap ({n} targets of radius {target_radius_m:g} m "
            f"on a {radius_m:g} m circle)",
        )
        _check(
            int(first_target) == first_target and 0 <= first_target < n,
            f"first_target: must be an integer in 0..{n - 1}, got {first_target}",
        )
        _check(direction in (1, -1), f"direction: must be +1 (counter-clockwise) or -1 (clockwise), got {direction}")
        _check(timeout_s > 0, f"timeout_s: must be > 0 s, got {timeout_s}")
        self.n_targets = n
        self.radius_m = float(radius_m)
        self.target_radius_m = float(target_radius_m)
        self.centre_radius_m = float(centre_radius_m)
        self.first_target = int(first_target)
        self.direction = int(direction)
        self.timeout_s = float(timeout_s)
        self.return_to_centre = bool(return_to_centre)
        ang = 2.0 * np.pi * np.arange(n) / n
        self.target_xy = np.column_stack([radius_m * np.cos(ang), radius_m * np.sin(ang)])  # (n, 2) m
        self.order: list[int] = [(self.first_target + self.direction * j) % n for j in range(n)]
        self._xy = self.target_xy.tolist()
        self.reset(0.0)

    def reset(self, t0: float) -> None:
        self.t0 = float(t0)
        self.done = False
        self._events = []
        self._phase = _WAIT
        self._j = 0  # position in self.order of the current/next target
        self.current_target = -1  # index of the target shown (-1 = none)
        self.targets_done = 0
        self.hits = 0
        self.misses = 0
        self.feedback = FEEDBACK_NONE
        self.feedback_t = 0.0
        self._t_onset = 0.0
        self._dmin = math.inf
        self.results: list[tuple[int, bool, float]] = []  # (target, hit, time to hit or timeout in s)

    def goal(self, out: np.ndarray) -> bool:
        """Fill ``out`` (2,) with the shown target's centre (m); False (and the centre) when none is shown."""
        k = self.current_target
        if k < 0:
            out[0] = 0.0
            out[1] = 0.0
            return False
        out[0] = self._xy[k][0]
        out[1] = self._xy[k][1]
        return True

    def _show_next(self, t: float) -> None:
        k = self.order[self._j]
        self.current_target = k
        self._t_onset = t
        self._dmin = math.inf
        self._phase = _ACTIVE
        x, y = self._xy[k]
        self._emit(
            t,
            0.0,
            "target_onset",
            {"target": k, "order": self._j, "angle_rad": 2.0 * math.pi * k / self.n_targets, "x_m": x, "y_m": y},
        )

    def _finish(self, t: float, hit: bool) -> None:
        k = self.current_target
        dt = t - self._t_onset
        if hit:
            self.hits += 1
            self.feedback = FEEDBACK_HIT
            self._emit(t, dt, "hit", {"target": k, "order": self._j, "time_to_hit_s": dt})
        else:
            self.misses += 1
            self.feedback = FEEDBACK_MISS
            self._emit(
                t,
                dt,
                "miss",
                {"target": k, "order": self._j, "timeout_s": self.timeout_s, "min_distance_m": self._dmin},
            )
        self.results.append((k, hit, dt))
        self.feedback_t = t
        self.targets_done += 1
        self._j += 1
        self.current_target = -1
        if self._j >= self.n_targets:
            self._phase = _DONE
            self.done = True
        elif self.return_to_centre:
            self._phase = _WAIT
        else:
            self._show_next(t)

    def step(
        self,
        t: float,
        p: np.ndarray,
        v: np.ndarray,
        r_out: MutableSequence[float],
        u_override_out: MutableSequence[float],
    ) -> bool:
        r_out[0] = 0.0
        r_out[1] = 0.0
        u_override_out[0] = 0.0
        u_override_out[1] = 0.0
        px, py = p.tolist()
        if self._phase == _WAIT:
            if math.hypot(px, py) <= self.centre_radius_m:
                self._show_next(t)
        if self._phase == _ACTIVE:
            tx, ty = self._xy[self.current_target]
            d = math.hypot(px - tx, py - ty)
            if d < self._dmin:
                self._dmin = d
            if d <= self.target_radius_m:
                self._finish(t, True)
            elif t - self._t_onset >= self.timeout_s:
                self._finish(t, False)
        return False

    def publish(self, a: memoryview, index: dict[str, int]) -> None:
        a[index["target"]] = float(self.current_target)
        a[index["targets_done"]] = float(self.targets_done)
        a[index["n_targets"]] = float(self.n_targets)
        a[index["feedback"]] = float(self.feedback)
        a[index["feedback_t"]] = self.feedback_t

"""The ``replay`` backend: re-drive a recorded condition through a (changed) controller.

A recorded trace (``cond-XX_y.f64/.json``, see docs/data-layout.md) holds the measured interaction force ``fx, fy``
(N) of every tick. :class:`ReplayDevice` feeds that force, tick by tick, as the human's force into the same
:class:`~experiment.devices.sim.HandleSim` plant the ``sim`` backend uses; the controller under test sees the
plant's response to its own commands. With ``positions=True`` the handle is instead *kinematically* replayed:
position and velocity come from the trace (``px, py, vx, vy``) whatever is commanded, and only the controller's
reaction is new (open-loop re-evaluation).

Row ``k`` of the trace is used at device sample ``k``; after the last row the device keeps reporting the last
force (or zero, ``hold_last=False``) and sets :attr:`finished`. ``sensor_noise=False`` (default) adds no noise on
top of the recorded (already noisy) force.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from experiment.devices.base import DeviceSpec, Sample
from experiment.devices.sim import SimDevice
from experiment.errors import UserError
from experiment.storage.timeseries import read_timeseries


class TraceHuman:
    """A "human" that exerts the recorded force of sample ``k`` at device sample ``k`` (N)."""

    def __init__(self, force: np.ndarray, dt: float, hold_last: bool = True) -> None:
        self.force_xy = np.ascontiguousarray(force, dtype=float)
        self.dt = dt
        self.hold_last = hold_last
        self.k = 0  # index of the row used by the next force() call

    def force(self, t: float, p: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
        n = self.force_xy.shape[0]
        k = self.k
        if k < n:
            out[0] = self.force_xy[k, 0]
            out[1] = self.force_xy[k, 1]
        elif self.hold_last and n:
            out[0] = self.force_xy[n - 1, 0]
            out[1] = self.force_xy[n - 1, 1]
        else:
            out[0] = 0.0
            out[1] = 0.0


def _load(trace: Path | str | pd.DataFrame) -> pd.DataFrame:
    if isinstance(trace, pd.DataFrame):
        return trace
    return read_timeseries(trace)


class ReplayDevice(SimDevice):
    """The sim device with a recorded trace's human force (optionally positions) as its human."""

    def __init__(
        self,
        trace: Path | str | pd.DataFrame,
        positions: bool = False,
        hold_last: bool = True,
        sensor_noise: bool = False,
        start_recorded: bool = False,
        seed: int = 0,
        spec: DeviceSpec | None = None,
        **physics,
    ) -> None:
        df = _load(trace)
        where = trace if not isinstance(trace, pd.DataFrame) else "trace"
        need = ["fx", "fy"] + (["px", "py", "vx", "vy"] if positions else [])
        missing = [c for c in need if c not in df.columns]
        if missing:
            raise UserError(f"{where}: columns: missing {', '.join(missing)} (needed by the replay device)")
        if len(df) == 0:
            raise UserError(f"{where}: trace has no rows to replay")
        spec = spec or DeviceSpec(name="replay")
        if not sensor_noise:
            physics.setdefault("force_noise_N", 0.0)
            physics.setdefault("pos_noise_m", 0.0)
            physics.setdefault("vel_noise_mps", 0.0)
        self.human_trace = TraceHuman(df[["fx", "fy"]].to_numpy(), spec.period_s, hold_last)
        super().__init__(human=self.human_trace, seed=seed, spec=spec, **physics)
        self.rows = len(df)
        self._pv = df[["px", "py", "vx", "vy"]].to_numpy(dtype=float) if positions else None
        self.positions = positions
        if start_recorded:  # the handle starts where the recording started (needs px, py, vx, vy)
            for i, (pc, vc) in enumerate((("px", "vx"), ("py", "vy"))):
                self.sim.axes[i].p, self.sim.axes[i].v = float(df[pc].iloc[0]), float(df[vc].iloc[0])

    @property
    def finished(self) -> bool:
        """True once every recorded row has been replayed."""
        return self.human_trace.k >= self.rows

    def read(self) -> Sample:
        s = super().read()
        if self._pv is not None:
            k = min(self.human_trace.k, self.rows - 1)
            row = self._pv[k]
            s.p[0], s.p[1], s.v[0], s.v[1] = row[0], row[1], row[2], row[3]
        return s

    def command(self, fx: float, fy: float) -> None:
        super().command(fx, fy)
        self.human_trace.k += 1

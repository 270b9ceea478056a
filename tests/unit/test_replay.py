"""The replay backend: a recorded session re-driven through the same controller reproduces it; through a changed
controller it differs; kinematic replay reports the recorded positions."""

from __future__ import annotations

import numpy as np
import pytest

from experiment.control.chain import ChainConfig, ControlChain
from experiment.devices import open_device
from experiment.devices.sim import SimDevice
from experiment.errors import UserError
from experiment.rt.clock import VirtualClock
from experiment.rt.loop import run
from experiment.rt.recorder import Recorder
from experiment.rt.rig import Rig
from experiment.storage.timeseries import read_timeseries

NO_NOISE = {"force_noise_N": 0.0, "pos_noise_m": 0.0, "vel_noise_mps": 0.0}


class Wave:
    def force(self, t, p, v, out) -> None:
        out[0] = 4.0 * np.sin(2 * np.pi * 0.7 * t)
        out[1] = 2.5 * np.sign(np.sin(2 * np.pi * 0.4 * t))


def chain() -> ControlChain:
    return ControlChain(ChainConfig.from_dict({"mpc": {"budget_us": 1e9}}), dt=0.001)


def drive(dev, stem, ticks: int = 1500, force_N: float = 12.5) -> None:
    core = Rig(device=dev, chain=chain()).core
    core.start_condition(recorder=Recorder(stem), limits={"force_N": force_N})
    run(core, VirtualClock(), max_ticks=ticks)
    core.end_condition()


@pytest.fixture
def recorded(tmp_path):
    dev = SimDevice(human=Wave(), seed=0, **NO_NOISE)
    dev.open()
    drive(dev, tmp_path / "cond-01_a")
    return tmp_path / "cond-01_a"


def test_replay_through_same_controller_reproduces_the_session(recorded, tmp_path):
    dev = open_device("replay", trace=recorded)
    drive(dev, tmp_path / "replay")
    a, b = read_timeseries(recorded), read_timeseries(tmp_path / "replay")
    cols = ["px", "py", "vx", "vy", "fx", "fy", "usx", "usy", "pdx", "pdy", "cmdx", "cmdy"]
    np.testing.assert_allclose(b[cols].to_numpy(), a[cols].to_numpy(), rtol=0, atol=1e-9)
    assert dev.finished


def test_replay_through_changed_controller_differs(recorded, tmp_path):
    dev = open_device("replay", trace=recorded)
    drive(dev, tmp_path / "replay", force_N=2.0)  # a much tighter MPC force limit
    a, b = read_timeseries(recorded), read_timeseries(tmp_path / "replay")
    np.testing.assert_array_equal(b[["fx", "fy"]].to_numpy(), a[["fx", "fy"]].to_numpy())  # same human
    assert np.abs(b["usx"]).max() <= 2.0 + 1e-6 < np.abs(a["usx"]).max()
    assert np.abs(b["px"] - a["px"]).max() > 1e-4


def test_kinematic_replay_reports_recorded_positions(recorded, tmp_path):
    dev = open_device("replay", trace=read_timeseries(recorded), positions=True)
    drive(dev, tmp_path / "kin", ticks=1000, force_N=1.0)
    a, b = read_timeseries(recorded), read_timeseries(tmp_path / "kin")
    np.testing.assert_array_equal(b[["px", "py", "vx", "vy"]].to_numpy(), a[["px", "py", "vx", "vy"]].to_numpy()[:1000])


def test_replay_after_the_end_holds_or_zeroes(recorded):
    for hold, expect in ((True, None), (False, 0.0)):
        dev = open_device("replay", trace=recorded, hold_last=hold)
        dev.enable()
        last = read_timeseries(recorded)[["fx", "fy"]].to_numpy()[-1]
        for _ in range(dev.rows + 5):
            s = dev.read()
            dev.command(0.0, 0.0)
        assert dev.finished
        np.testing.assert_allclose(s.f, last if expect is None else [0.0, 0.0])


def test_replay_input_errors(tmp_path, recorded):
    with pytest.raises(UserError, match="missing column dictionary"):
        open_device("replay", trace=tmp_path / "nope")
    df = read_timeseries(recorded).drop(columns=["fy"])
    with pytest.raises(UserError, match="columns: missing fy"):
        open_device("replay", trace=df)

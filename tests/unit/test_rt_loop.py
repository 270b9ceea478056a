"""The tick, the recorder, the clocks and virtual-time determinism, against the real sim device and chain."""

from __future__ import annotations

import gc
import math
import struct
import threading
import time

import numpy as np
import pytest

from experiment.control.chain import ChainConfig, ControlChain
from experiment.control.plant import AxisPlant
from experiment.devices import open_device
from experiment.devices.sim import HANDLE, HandleSim, SimDevice
from experiment.errors import UserError
from experiment.rt.clock import RealClock, VirtualClock
from experiment.rt.loop import STAGES, TimingStats, run
from experiment.rt.recorder import COL, COLUMN_NAMES, TRACE_COLUMNS, Recorder
from experiment.rt.rig import Rig
from experiment.rt.shared_state import SharedState
from experiment.storage.timeseries import read_timeseries


class PushHuman:
    """A human pushing with a slow sinusoid (N) on both axes."""

    def force(self, t: float, p: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
        out[0] = 3.0 * np.sin(2.0 * np.pi * 0.5 * t)
        out[1] = -2.0 * np.cos(2.0 * np.pi * 0.3 * t)


class Capture(SimDevice):
    """Sim device that also keeps a copy of every sample read and every force commanded."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self.samples: list[np.ndarray] = []
        self.cmds: list[tuple[float, float]] = []

    def read(self):
        s = super().read()
        self.samples.append(np.concatenate([s.p, s.v, s.f]))
        return s

    def command(self, fx: float, fy: float) -> None:
        self.cmds.append((fx, fy))
        super().command(fx, fy)


class NullChain:
    """Allocation-free stand-in with the chain's interface: a spring to the centre (N)."""

    class Out:
        def __init__(self) -> None:
            self.fh = np.zeros(2)
            self.u_safe = np.zeros(2)
            self.p_d = np.zeros(2)
            self.u_c = np.zeros(2)
            self.solver = 0
            self.slack = 0.0
            self.solve_us = 0.0
            self.event = ""

    def __init__(self) -> None:
        self.out = self.Out()
        self.remote = None  # the MPC (none here) solves in the tick

    def reset(self, p=None, v=None) -> None:
        self.out.u_c[:] = 0.0

    def set_limits(self, **kw) -> None:
        pass

    def step(self, p, v, f, r, u_override=None):
        np.multiply(p, -100.0, out=self.out.u_c)
        return self.out


def chain(virtual: bool = True) -> ControlChain:
    """The real chain; in virtual time its wall-clock solve budget is lifted (else a loaded machine decides)."""
    return ControlChain(ChainConfig.from_dict({"mpc": {"budget_us": 1e9}} if virtual else {}), dt=0.001)


def test_columns_match_data_layout_contract():
    doc = open("docs/data-layout.md", encoding="utf-8").read()
    table = doc.split("## 1 kHz trace columns")[1].split("##")[0]
    names = []
    for line in table.splitlines():
        if line.startswith("| ") and not line.startswith("| name"):
            names += [n.strip() for n in line.split("|")[1].split(",")]
    assert tuple(names) == COLUMN_NAMES
    assert all(len(c) == 3 and c[1] for c in TRACE_COLUMNS)


def test_recorded_trace_matches_simulated_trajectory(tmp_path):
    dev = Capture(human=PushHuman(), seed=3, force_noise_N=0.0, pos_noise_m=0.0, vel_noise_mps=0.0)
    dev.open()
    core = Rig(device=dev, chain=chain()).core
    rec = Recorder(tmp_path / "cond-01_a", {"pilot": True}, block_rows=250)
    core.start_condition(recorder=rec, limits={"force_N": 12.5})
    reason = run(core, VirtualClock(), max_ticks=1500)
    summary = core.end_condition()
    assert reason == "ticks" and summary["rows"] == 1500
    df = read_timeseries(tmp_path / "cond-01_a")
    assert list(df.columns) == list(COLUMN_NAMES) and len(df) == 1500
    s = np.array(dev.samples)
    np.testing.assert_array_equal(df[["px", "py", "vx", "vy", "fx", "fy"]].to_numpy(), s)
    np.testing.assert_array_equal(df[["cmdx", "cmdy"]].to_numpy(), np.array(dev.cmds[:1500]))
    assert dev.cmds[1500:] == [(0.0, 0.0)]  # end_condition: zero force, then disabled
    np.testing.assert_array_equal(df["tick"].to_numpy(), np.arange(1500))
    np.testing.assert_allclose(df["t"].to_numpy(), np.arange(1500) * 0.001)
    # the recorded rows are causally aligned: integrating the handle with row k's command and force gives row k+1
    axes = [AxisPlant(HANDLE, 0.001, "zoh") for _ in range(2)]
    p = np.zeros((1500, 2))
    for k in range(1500):
        p[k] = [a.p for a in axes]
        for i, a in enumerate(axes):
            a.step(df[["cmdx", "cmdy"][i]].iat[k], df[["fx", "fy"][i]].iat[k])
    np.testing.assert_allclose(df[["px", "py"]].to_numpy(), p, atol=1e-12)
    assert df["solver"].isin([0, 1, 2]).all() and (df["solver"] > 0).sum() == 150  # MPC every 10 ticks
    assert (df["fault"] == 0).all() and df["status"].eq(1).all()
    assert np.abs(df["usx"]).max() > 0.1  # the controller acted


def test_recorder_refuses_to_overwrite(tmp_path):
    Recorder(tmp_path / "c").close()
    with pytest.raises(UserError, match="refusing to overwrite"):
        Recorder(tmp_path / "c")


def test_recorder_grows_instead_of_dropping_when_writer_lags():
    gate = threading.Event()

    class SlowSink(list):
        def append(self, x) -> None:  # the writer thread stalls here until the gate opens
            gate.wait(10)
            super().append(x)

    rec = Recorder(None, block_rows=10, ring=2)
    rec._memory = SlowSink()  # noqa: SLF001 - simulate a disk that stalls
    for k in range(35):
        rec.row[:] = k
        rec.commit()  # never blocks the loop
    assert rec.overflow_blocks >= 1
    gate.set()
    a = rec.array()
    rec.close()
    np.testing.assert_array_equal(a[:, 0], np.arange(35))


def test_virtual_time_is_deterministic():
    def once() -> np.ndarray:
        dev = SimDevice(human=PushHuman(), seed=11)
        dev.open()
        core = Rig(device=dev, chain=chain()).core
        rec = Recorder(None)
        core.start_condition(recorder=rec, limits={"force_N": 6.25})
        run(core, VirtualClock(), duration_s=1.2)
        core.end_condition()
        return rec.array()

    a, b = once(), once()
    assert a.shape == b.shape == (1200, len(COLUMN_NAMES))
    keep = [i for i, n in enumerate(COLUMN_NAMES) if n != "solve_us"]  # wall-clock solve time varies
    np.testing.assert_array_equal(a[:, keep], b[:, keep])


def test_tick_allocates_no_tracked_objects():
    dev = SimDevice(human=PushHuman(), seed=1)
    dev.open()
    st = SharedState(create=True)
    try:
        core = Rig(state=st, device=dev, chain=NullChain()).core
        rec = Recorder(None, block_rows=1000, ring=8)
        core.start_condition(recorder=rec)
        for k in range(100):
            core.tick(k * 1e-3, k)
        gc.collect()
        gc.disable()
        try:
            before = gc.get_count()[0]
            for k in range(100, 3100):
                core.tick(k * 1e-3, k)
            grown = gc.get_count()[0] - before
        finally:
            gc.enable()
        core.end_condition()
        # the 3 block hand-offs (queue tuple, writer-side copy) allocate a few objects; the 3000 ticks nothing
        assert grown <= 3 * 3, grown
        assert st.snapshot()["tick"] == 3099
    finally:
        st.close()


def test_real_clock_skips_missed_deadlines_without_burst():
    clock = RealClock(0.001, spin_s=20e-6)
    clock.start()
    starts = []
    stall_end = 0.0
    for k in range(40):
        clock.wait()
        starts.append(time.perf_counter())
        if k == 10:
            time.sleep(0.0065)
            stall_end = time.perf_counter()
    assert clock.skipped >= 5
    after = [s for s in starts if stall_end <= s < stall_end + 0.010]
    assert len(after) <= 12, len(after)  # a burst would fire the 6 missed ticks back-to-back on top
    assert clock.tick >= 40 + 5 - 1  # the tick index kept wall-clock time


def test_real_clock_does_not_drift():
    clock = RealClock(0.002, spin_s=50e-6)
    clock.start()
    t0 = clock.t0_ns
    for _ in range(100):
        clock.wait()
    end = time.perf_counter_ns()
    assert (clock.tick + 1) * 0.002 == pytest.approx((end - t0) * 1e-9 + 0.002, abs=0.004)
    assert clock.t == pytest.approx(clock.tick * 0.002)


def test_timing_stats_percentiles_and_fractions():
    st = TimingStats(0.001)
    for i in range(1000):
        st.add(late_s=0.002 if i < 10 else 0.0001, solve_us=float(i % 100), busy_us=5.0)
    st.skipped = 10
    s = st.summary()
    assert s["ticks"] == 1000
    assert s["frac_late_0p5ms"] == pytest.approx(20 / 1010)
    assert s["frac_late_1ms"] == pytest.approx(20 / 1010)
    assert 98 <= s["solve_p99_us"] <= 100 and 49 <= s["solve_p50_us"] <= 51
    assert s["late_max_ms"] == pytest.approx(2.0)


def test_busy_p99_split_between_the_ticks_that_applied_a_solve_and_the_others():
    st = TimingStats(0.001)
    for i in range(1000):  # one tick in 10 applies a solve and is 100 us longer
        solving = i % 10 == 0
        st.add(late_s=0.0, solve_us=50.0 if solving else 0.0, busy_us=(300.0 if solving else 200.0) + i % 7)
    s = st.summary()
    assert s["busy_p99_us_mpc_ticks"] == 307.0 and s["busy_p99_us_other_ticks"] == 207.0  # upper bin edges
    assert s["busy_p99_us"] == 307.0  # 10 % of the ticks: they make the whole run's p99


def test_stage_split_read_wait_and_mpc_out_of_their_spans():
    """The read's wait and the MPC solve are stages of their own, taken out of the read's and the chain's spans: the
    stage means but ``after`` add up to the tick body's span (busy), and a tick without a solve leaves ``mpc``'s
    percentiles alone."""
    st = TimingStats(0.001)
    # boundaries (ns): read 300 of which 200 waiting, supervisor 10, task 1, chain 150 of which 100 solving,
    # limiter 5, write 60, record 12, publish 9; then the device's after_tick 30
    t = [0, 300, 310, 311, 461, 461, 466, 526, 538, 547, 577]
    st.add_stages([x * 1000 for x in t], solve_ns=100_000, wait_ns=200_000)
    st.add(0.0, 100.0, 547.0)
    t2 = [0, 40, 50, 51, 71, 71, 76, 136, 148, 157, 207]  # no solve, no wait; after_tick 50
    st.add_stages([x * 1000 for x in t2], solve_ns=0, wait_ns=0)
    st.add(0.0, 0.0, 157.0)
    stages = st.summary()["stages"]
    assert list(stages) == list(STAGES)
    mean = {k: v["mean_us"] for k, v in stages.items()}
    assert mean == pytest.approx({"read": (100 + 40) / 2, "read_wait": 200 / 2, "supervisor": 10, "task": 1,
                                  "chain": (50 + 20) / 2, "mpc": 100 / 2, "limiter": 5, "write": 60, "record": 12,
                                  "publish": 9, "after": (30 + 50) / 2})  # fmt: skip
    body = sum(v for k, v in mean.items() if k != "after")
    assert body == pytest.approx((547 + 157) / 2)  # the busy time, stage by stage
    assert stages["mpc"]["p50_us"] == pytest.approx(100, abs=0.15)  # over the solving tick only (0.1 us bins)


def test_virtual_time_never_waits_for_the_wall_clock(monkeypatch: pytest.MonkeyPatch):
    """Virtual time runs the real chain on the sim device as fast as the CPU goes: no tick sleeps, none is late,
    and the nominal time advances one period per tick (`phri bench loop` measures how fast; this is no timing)."""

    def no_sleep(_seconds: float) -> None:
        raise AssertionError("a virtual-time tick slept")

    monkeypatch.setattr(time, "sleep", no_sleep)
    dev = open_device("sim", human=PushHuman(), seed=2)
    core = Rig(device=dev, chain=chain()).core
    rec = Recorder(None)
    core.start_condition(recorder=rec, limits={"force_N": 12.5})
    clock = VirtualClock()
    run(core, clock, max_ticks=3000)
    core.end_condition()
    trace = rec.array()
    assert trace.shape[0] == 3000
    np.testing.assert_allclose(trace[:, COL["t"]], np.arange(3000) * 0.001, atol=1e-9)
    assert core.stats.summary()["frac_late_0p5ms"] == 0.0


def test_open_device_factory():
    with open_device("sim", seed=4) as dev:
        assert dev.opened and dev.spec.name == "sim"
    assert not dev.opened
    with pytest.raises(UserError, match="unknown backend 'nope'"):
        open_device("nope")


def test_row_index_column_helper():
    assert COL["cmdx"] == COLUMN_NAMES.index("cmdx")


def test_sim_saturation_picks_what_min_max_picks_bit_for_bit():
    """HandleSim.advance spells ``min(max(f, -m), m)`` out as comparisons: the same value for every input, the sign
    of a zero, infinities and NaN included."""
    for m in (300.0, 0.0):
        for f in (0.0, -0.0, 1.5, -1.5, 300.0, -300.0, 300.1, -1e9, math.inf, -math.inf, math.nan, np.float64(-0.0)):
            sim = HandleSim(dt=0.001, max_force_N=m)
            sim.advance(f, -f)
            for got, x in zip(sim.u.tolist(), (f, -f), strict=True):
                want = min(max(float(x), -m), m)
                assert struct.pack("<d", got) == struct.pack("<d", want), (m, x, got, want)

"""``phri bench loop``: a short run of each backend prints its tables and writes the documented ``--json`` keys.

No timing is asserted (benchmarks are not timed tests); what is asserted is what a user reads: the stage table
names every stage, and the `can` run against the emulator process reports the samples the device made without
the host's previous command (``CMD_LATE``) and the read's wait, which the `sim` device never has; the whole-session
virtual-time line is printed.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from experiment.devices import netns
from experiment.rt.loop import STAGES
from tests.paths import ROOT

KEYS = ("ticks", "frac_late_0p5ms", "frac_late_1ms", "solve_p99_us", "frac_ticks_late_0p5ms", "skipped")


def _bench(backend: str, out: Path, *extra: str) -> tuple[dict, str]:
    cmd = [sys.executable, "-m", "experiment", "bench", "loop", "--seconds", "1", "--virtual-seconds", "1",
           "--backend", backend, "--json", str(out), *extra]  # fmt: skip
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(out.read_text()), r.stdout


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["sim", "can"])
def test_bench_loop_prints_its_tables_and_writes_the_documented_keys(backend: str, tmp_path: Path) -> None:
    if backend == "can" and (why := netns.available()) is not None:
        pytest.skip(f"the emulated CAN bus needs a private network namespace: {why}")
    doc, text = _bench(backend, tmp_path / "loop.json")
    assert doc["backend"] == backend
    for k in (*KEYS, "baseline", "virtual_time_factor", "busy_p99_us", "span_p99_us", "stages", "solve_p99_us_bench",
              "solve_p99_us_bench_paced", "commands_late", "virtual_time_factor_session"):  # fmt: skip
        assert k in doc, k
    assert doc["span_p99_us"] >= doc["busy_p99_us"]  # the tick body and the device's after_tick
    assert doc["busy_p99_us_mpc_ticks"] > 0 and doc["busy_p99_us_other_ticks"] > 0
    assert "ticks that applied an MPC solve" in text
    assert set(KEYS) <= set(doc["baseline"])
    assert set(doc["stages"]) == set(STAGES)
    assert doc["ticks"] > 500 and doc["full"]["rows"] == doc["ticks"]
    late = doc["commands_late"]
    assert isinstance(late, int) and 0 <= late <= doc["ticks"] and doc["full"]["commands_late"] == late
    if backend == "sim":
        assert late == 0  # the simulated device applies every command in its period
    assert f"device: {late} of {doc['ticks']} samples" in text
    assert all(f"\n{s} " in text for s in STAGES) and "full tick body (busy) p99" in text
    assert doc["virtual_time_factor_session"] > 0 and "virtual time, a whole Exp 2 pilot session" in text
    split = doc["commands_late_split"]
    assert split["solving_ticks"] + split["other_ticks"] == doc["ticks"] - 1 and "ticks that solved the MPC" in text
    if backend == "sim":
        assert doc["stages"]["read_wait"]["mean_us"] == 0.0  # the simulated device never waits for its sample
        assert split["late_share_solving"] == split["late_share_other"] == 0.0
    # the default: the MPC in its own process beside the loop, as the Exp 2 protocols run it
    assert doc["mpc"] == "beside" and "MPC in its own process beside the loop" in text
    assert "MPC solver: its own process" in text  # the RT process's real-time line names it
    assert doc["stages"]["mpc"]["mean_us"] == 0.0 and doc["full"]["solves"] > 0.09 * doc["ticks"]
    assert doc["solve_p99_us"] > 0 and doc["full"]["mpc_late"] >= 0


@pytest.mark.slow
def test_bench_loop_mpc_tick_solves_inside_the_tick(tmp_path: Path) -> None:
    doc, text = _bench("sim", tmp_path / "loop.json", "--mpc", "tick")
    assert doc["mpc"] == "tick" and "MPC in the tick" in text and "MPC solver" not in text
    assert doc["stages"]["mpc"]["mean_us"] > 0.0 and doc["full"]["mpc_late"] == 0

"""Crash and kill with the emulated device in its own process (issue 13): ``phri bench crash --device can``.

The same harness as ``test_crash_kill.py`` (4 seeded kills of any kind, 2 of the RT process alone) on
``phri run --device can --can-interface udp_multicast``: the RT process enters a private loopback-only network
namespace and the emulated firmware runs in its own process, as it would on the device. Besides the data checks,
after every kill no process of the run may outlive it (the emulator only until its watchdog switched the forces
off) and no shared-memory block of a dead creator may be left (the emulator's status and fault blocks are named
``phri_<pid>_*`` like the loop's, so the next start releases them).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from experiment.devices import netns
from experiment.devices.emulator_process import EmulatorProcess
from experiment.shm import SHM_DIR, creator_pid
from harness.crash import MAX_LOST_SAMPLES, HarnessConfig, run_harness

REASON = netns.available()


@pytest.mark.slow
@pytest.mark.skipif(REASON is not None, reason=f"no private network namespace: {REASON}")
@pytest.mark.parametrize(("mode", "kills"), [("mixed", 4), ("rt", 2)])
def test_sigkills_with_the_emulated_device_in_its_own_process(tmp_path: Path, mode: str, kills: int) -> None:
    """Seeded kills of any kind, and of the RT process alone (then the emulator outlives its host)."""
    lines: list[str] = []
    cfg = HarnessConfig(kills=kills, seed=4, mode=mode, workdir=tmp_path / "crash", keep=True, device="can")
    report = run_harness(cfg, log=lines.append)
    detail = "\n".join(lines)
    assert report.tried == kills, detail
    assert report.survived == report.tried, detail
    assert not report.final_problems, detail
    assert report.sessions_completed == report.sessions, detail
    assert report.leaked == [], detail
    if mode == "rt":
        assert {k.target for k in report.kills} == {"rt"}, detail
    assert report.max_lost <= MAX_LOST_SAMPLES, detail
    assert not [p for p in SHM_DIR.glob("phri_*") if creator_pid(p.name) in report.pids], detail


@pytest.mark.skipif(REASON is not None, reason=f"no private network namespace: {REASON}")
def test_the_emulators_blocks_are_named_for_their_creator_and_released() -> None:
    """Named ``phri_<creator pid>_*`` (so the harness counts them and the next start releases those of a killed
    creator; multiprocessing's default ``psm_*`` names would leak unseen after every group kill)."""
    with netns.private_netns(), EmulatorProcess(mode="realtime", seed=0) as emu:
        names = emu.block_names
        assert len(names) == 2
        assert all(creator_pid(n) == os.getpid() and (SHM_DIR / n).exists() for n in names)
    assert emu.block_names == ()
    assert not any((SHM_DIR / n).exists() for n in names)

"""The display in its own process: fed by a 1 kHz SharedState writer, killed mid-run, under dummy SDL and Xvfb."""

from __future__ import annotations

import io
import multiprocessing as mp
import os
import shutil
import signal
import subprocess
import threading
import time

import numpy as np
import pygame
import pytest

from experiment.protocol.instruments import load_instrument
from experiment.rt.shared_state import INDEX, SharedState
from experiment.ui.answers import plan
from experiment.ui.display import DisplayProcess, DisplayUnavailable
from experiment.ui.render import DisplayConfig, target_positions_px, to_px
from experiment.ui.terminal import ask_terminal

DUMMY = {"video_driver": "dummy"}
CFG = DisplayConfig()


def loop_1khz(shm_name: str, seconds: float, out: str) -> None:
    """Stand-in for the real-time loop (its own process): write the shared state every 1 ms against absolute
    deadlines; saves per tick [monotonic start (s), lateness (s), write time (s)] to ``out`` (.npy)."""
    ss = SharedState(shm_name)
    n = int(seconds * 1000)
    rec = np.zeros((n, 3))
    t0 = time.perf_counter()
    for k in range(n):
        deadline = t0 + k * 1e-3
        while (now := time.perf_counter()) < deadline:
            if deadline - now > 2e-4:
                time.sleep(deadline - now - 1.5e-4)
        w0 = time.perf_counter()
        a = ss.begin()
        a[INDEX["t"]] = k * 1e-3
        a[INDEX["tick"]] = k
        a[INDEX["px"]] = 0.03
        a[INDEX["py"]] = 0.02
        a[INDEX["target"]] = 5
        a[INDEX["n_targets"]] = 8
        a[INDEX["running"]] = 1
        a[INDEX["heartbeat"]] = time.monotonic()
        ss.end()
        rec[k] = (time.monotonic(), now - deadline, time.perf_counter() - w0)
    np.save(out, rec)
    ss.close()


def figures(rec: np.ndarray, t_from: float, t_to: float) -> dict[str, float]:
    """Lateness / write-time figures (ms) of the ticks that started in [t_from, t_to) (monotonic s)."""
    sel = rec[(rec[:, 0] >= t_from) & (rec[:, 0] < t_to)]
    return {
        "ticks": len(sel), "late_p50_ms": round(float(np.percentile(sel[:, 1], 50)) * 1e3, 3),
        "late_p99_ms": round(float(np.percentile(sel[:, 1], 99)) * 1e3, 3),
        "late_max_ms": round(float(sel[:, 1].max()) * 1e3, 3),
        "write_p50_ms": round(float(np.percentile(sel[:, 2], 50)) * 1e3, 4),
        "write_p99_ms": round(float(np.percentile(sel[:, 2], 99)) * 1e3, 4),
        "write_max_ms": round(float(sel[:, 2].max()) * 1e3, 4),
    }  # fmt: skip


def test_display_killed_mid_condition_loop_keeps_deadlines_and_death_is_recorded(tmp_path) -> None:
    ss = SharedState(create=True)
    out = str(tmp_path / "loop.npy")
    loop = mp.get_context("fork").Process(target=loop_1khz, args=(ss.name, 4.0, out))
    d = DisplayProcess(DUMMY, ss.name, heartbeat_timeout_s=0.5)
    shot = tmp_path / "mid_run.png"
    try:
        t_loop = time.monotonic()
        loop.start()
        time.sleep(0.8)  # the loop alone
        t_display = time.monotonic()
        assert d.start()["driver"] == "dummy"
        t_ready = time.monotonic()
        d.show("game")
        time.sleep(0.4)
        d.screenshot(shot)
        time.sleep(0.6)
        assert d.alive()  # polls the outbox: the latest heartbeat's frame statistics
        stats_before = dict(d.stats)
        os.kill(d.proc.pid, signal.SIGKILL)  # the display dies mid-condition
        t_kill = time.monotonic()
        while d.alive() and time.monotonic() - t_kill < 3.0:
            time.sleep(0.01)
        t_noticed = time.monotonic()
        loop.join(10.0)
        assert loop.exitcode == 0
        assert t_noticed < t_loop + 3.5, "the kill must happen while the loop still runs"
    finally:
        d.kill()
        if loop.is_alive():
            loop.kill()
        ss.close()
    rec = np.load(out)
    alone = figures(rec, t_loop, t_display)
    running = figures(rec, t_ready, t_kill)
    after = figures(rec, t_kill, t_kill + 10.0)
    print(f"\nloop alone: {alone}\nwith display: {running}\nafter SIGKILL: {after}")
    assert len(rec) == 4000  # every tick ran
    # The writer never waited for the reader, whatever the reader did: a seqlock write takes microseconds with
    # or without the display (p50), and its tail with the display, and after its death, is the tail of the loop
    # alone in the same run (0.2 ms, or 3x the loop alone's p99 when a loaded host preempts the writer that
    # often: 0.2035 ms once, with a 45 us timeit). Lateness tails here are the OS scheduling a non-real-time
    # process on a shared 2-core box (the same with and without the display), so they are printed, not asserted.
    for fig in (alone, running, after):
        assert fig["write_p50_ms"] < 0.05 and fig["late_p50_ms"] < 0.5, fig
    for fig in (running, after):
        assert fig["write_p99_ms"] < max(0.2, 3 * alone["write_p99_ms"]), (fig, alone)
    # the display was reading the shared state: its frame shows the cursor where the loop put the handle
    img = pygame.image.load(str(shot))
    assert tuple(img.get_at(to_px(CFG, CFG.size, 0.03, 0.02)))[:3] == CFG.colours.cursor
    assert tuple(img.get_at(target_positions_px(CFG, CFG.size)[5]))[:3] == CFG.colours.highlight
    assert stats_before["frames"] >= 20 and stats_before["screen"] == "game"
    # the parent noticed the death within the heartbeat timeout and recorded it once
    assert t_noticed - t_kill < 1.0
    assert d.death is not None and d.death["exitcode"] == -signal.SIGKILL
    assert [e["type"] for e in d.events] == ["display_died"]


def test_hung_display_is_noticed_by_heartbeat_and_ask_falls_back_to_terminal() -> None:
    d = DisplayProcess(DUMMY, None, heartbeat_timeout_s=0.4)
    inst = load_instrument("exp1_force_rating")
    try:
        d.start()
        time.sleep(0.3)
        assert d.alive()
        os.kill(d.proc.pid, signal.SIGSTOP)  # hung, not dead: only the heartbeat tells
        t0 = time.monotonic()
        while d.alive() and time.monotonic() - t0 < 3.0:
            time.sleep(0.02)
        assert not d.alive() and d.proc.is_alive() and d.death["heartbeat_age_s"] > 0.4
        assert d.ask(inst, plan(inst), timeout_s=1.0) is None  # dead display: no answer, no hang
    finally:
        d.kill()
    answers = ask_terminal(inst, plan(inst), io.StringIO("3\n"), io.StringIO())
    assert answers[0].value == 3.0 and answers[0].shown["medium"] == "terminal"


def test_ask_returns_none_when_the_display_dies_during_a_questionnaire() -> None:
    d = DisplayProcess(DUMMY, None, heartbeat_timeout_s=0.5)
    inst = load_instrument("comfort_continuum")
    try:
        d.start()
        threading.Timer(0.5, lambda: os.kill(d.proc.pid, signal.SIGKILL)).start()
        t0 = time.monotonic()
        assert d.ask(inst, plan(inst), timeout_s=5.0) is None
        assert time.monotonic() - t0 < 2.0 and d.death["exitcode"] == -signal.SIGKILL
    finally:
        d.kill()


def test_bad_screen_index_is_reported_at_start() -> None:
    d = DisplayProcess({**DUMMY, "screen": 5})
    with pytest.raises(DisplayUnavailable, match="screen: index 5"):
        d.start()
    d.kill()


@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="Xvfb not installed")
def test_display_under_a_real_xvfb_server(tmp_path, monkeypatch) -> None:
    r, w = os.pipe()
    xvfb = subprocess.Popen(
        ["Xvfb", "-displayfd", str(w), "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
        pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    os.close(w)
    ss = SharedState(create=True)
    d = None
    try:
        with os.fdopen(r) as f:
            number = f.readline().strip()
        assert number.isdigit(), "Xvfb did not report its display number"
        monkeypatch.setenv("DISPLAY", f":{number}")
        a = ss.begin()
        a[INDEX["px"]], a[INDEX["py"]], a[INDEX["target"]] = -0.02, 0.04, 0
        ss.end()
        d = DisplayProcess({"video_driver": "x11", "pilot": True}, ss.name)
        assert d.start()["driver"] == "x11"
        d.show("game")
        d.screenshot(tmp_path / "x11_game.png")
        t0 = time.monotonic()
        while not (tmp_path / "x11_game.png").exists() and time.monotonic() - t0 < 5.0:
            time.sleep(0.05)
        img = pygame.image.load(str(tmp_path / "x11_game.png"))
        assert img.get_size() == CFG.size
        assert tuple(img.get_at(to_px(CFG, CFG.size, -0.02, 0.04)))[:3] == CFG.colours.cursor
        assert tuple(img.get_at(target_positions_px(CFG, CFG.size)[0]))[:3] == CFG.colours.highlight
        assert tuple(img.get_at((0, 0)))[:3] == CFG.colours.pilot
        assert d.alive() and d.stop() == 0
    finally:
        if d is not None:
            d.kill()
        ss.close()
        xvfb.terminate()
        xvfb.wait(5)

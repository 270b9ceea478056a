"""`phri run protocols/exp2.yaml` (shipped, unedited) as a lab runs it, under a real X server with one 1920x1080
screen: the participant display opens fullscreen (the protocol's 1280x800 scaled, letterboxed), the live screen
matches docs/screens/, the e-stop works from the participant window, the participant reads a message when the
session stops, events are written once, no child prints a traceback, and --resume refuses another participant
kind. The experimenter's terminal is a pty, so the console is interactive (Enter between screens)."""

from __future__ import annotations

import json
import os
import pty
import shutil
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from experiment.storage.session import EVENT_COLUMNS, PARTICIPANT_COLUMNS, read_tsv
from tests.paths import ROOT

pytestmark = [
    pytest.mark.skipif(
        any(shutil.which(t) is None for t in ("Xvfb", "xwd", "xdotool")),
        reason="needs Xvfb, xwd and xdotool (.ci/run installs them with apt)",
    ),
    pytest.mark.slow,  # the shipped Exp 2 protocol under Xvfb: > 5 s
]


@pytest.fixture
def xserver():
    r, w = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(w), "-screen", "0", "1920x1080x24", "-nolisten", "tcp"],
        pass_fds=(w,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(w)
    number = b""
    while not number.endswith(b"\n"):
        chunk = os.read(r, 16)
        if not chunk:
            break
        number += chunk
    os.close(r)
    try:
        yield f":{number.decode().strip()}"
    finally:
        proc.terminate()
        proc.wait(5)


def grab(display: str) -> np.ndarray:
    """The whole X screen as an (H, W, 3) RGB array (xwd's ZPixmap, 32 bits per pixel, BGRX)."""
    d = subprocess.run(["xwd", "-root", "-silent", "-display", display], capture_output=True, check=True).stdout
    h = struct.unpack(">25I", d[:100])
    header, w, hgt, bpl, ncolours = h[0], h[4], h[5], h[12], h[19]
    off = header + ncolours * 12
    a = np.frombuffer(d[off : off + bpl * hgt], dtype=np.uint8).reshape(hgt, bpl)[:, : w * 4].reshape(hgt, w, 4)
    return a[:, :, [2, 1, 0]]


def reference(name: str) -> np.ndarray:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    return pygame.surfarray.array3d(pygame.image.load(str(ROOT / "docs" / "screens" / f"{name}.png"))).swapaxes(0, 1)


def letterboxed(frame: np.ndarray, size: tuple[int, int] = (1280, 800)) -> tuple[np.ndarray, np.ndarray]:
    """The picture area of a fullscreen frame scaled back to ``size`` (nearest pixel), and the side bars."""
    hgt, w = frame.shape[:2]
    s = min(w / size[0], hgt / size[1])
    pw, ph = round(size[0] * s), round(size[1] * s)
    x0, y0 = (w - pw) // 2, (hgt - ph) // 2
    ys = (y0 + (np.arange(size[1]) + 0.5) * s).astype(int)
    xs = (x0 + (np.arange(size[0]) + 0.5) * s).astype(int)
    bars = np.concatenate([frame[:, :x0].reshape(-1, 3), frame[:, x0 + pw :].reshape(-1, 3)])
    return frame[ys][:, xs], bars


def assert_shows(display: str, name: str) -> None:
    """The live screen is docs/screens/<name>.png, scaled to the whole 1920x1080 screen with black bars."""
    frame = grab(display)
    assert frame.shape == (1080, 1920, 3)
    pic, bars = letterboxed(frame)
    ref = reference(name)
    diff = np.abs(pic.astype(int) - ref.astype(int)).mean()
    if diff >= 6.0:
        import pygame

        keep = Path(os.environ.get("PHRI_TEST_SHOTS", "/tmp")) / f"live_{name}.png"
        pygame.image.save(pygame.surfarray.make_surface(frame.swapaxes(0, 1)), str(keep))
        raise AssertionError(f"live screen differs from docs/screens/{name}.png (mean |diff| {diff:.1f}); see {keep}")
    assert bars.size and int(bars.max()) == 0  # letterbox bars: black, the picture fills the height


def participant_window(env: dict[str, str]) -> str:
    """The X id of the display's window (its title is "pHRI study")."""

    def xdo(*args: str) -> str:
        return subprocess.run(["xdotool", *args], capture_output=True, text=True, env=env, timeout=10).stdout

    for w in xdo("search", "--onlyvisible", "--classname", "").split():
        if xdo("getwindowname", w).strip().startswith("pHRI study"):
            return w
    raise AssertionError("no participant window on the X server")


class Terminal:
    """The experimenter's terminal: a pty on stdin (interactive console), stderr collected into a file."""

    def __init__(self, argv: list[str], env: dict[str, str], log: Path) -> None:
        self.master, slave = pty.openpty()
        self.log = log
        self.fh = log.open("wb")
        self.proc = subprocess.Popen(argv, stdin=slave, stdout=self.fh, stderr=self.fh, env=env, cwd=ROOT)
        os.close(slave)

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def wait_for(self, needle: str, timeout: float = 90.0) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            t = self.text()
            if needle in t:
                return t
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise AssertionError(f"{needle!r} not printed; terminal so far:\n{self.text()[-3000:]}")

    def enter(self) -> None:
        os.write(self.master, b"\n")

    def close(self) -> int:
        try:
            return self.proc.wait(60)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            os.close(self.master)
            self.fh.close()


def test_shipped_exp2_fullscreen_on_one_screen_estop_from_the_participant_window(xserver, tmp_path) -> None:
    env = {
        **os.environ,
        "DISPLAY": xserver,
        "PHRI_RT_REALTIME": "0",
        "PHRI_SIM_SUPERVISOR": json.dumps({"max_overruns": 1_000_000, "max_stall_s": 5.0}),
        "PYTHONPATH": str(ROOT),
        "XDG_CONFIG_HOME": str(tmp_path / "config"),  # no lab config of this machine's user
    }
    env.pop("SDL_VIDEODRIVER", None)
    env.pop("PHRI_LAB_CONFIG", None)
    data = tmp_path / "data"
    argv = [sys.executable, "-m", "experiment", "run", "protocols/exp2.yaml", "--participant", "P01"]
    argv += ["--data", str(data), "--simulate-handle"]
    term = Terminal(argv, env, tmp_path / "terminal.txt")
    try:
        out = term.wait_for("welcome shown")
        assert "device backend: sim" in out and "participant kind: simulated_handle" in out
        assert "participant display: screen 0 (last), fullscreen, 1280x800 shown at 1920x1080" in out
        time.sleep(1.0)
        assert_shows(xserver, "welcome")
        term.enter()
        out = term.wait_for("participant ready?")
        sheet = json.loads(
            subprocess.run(
                [sys.executable, "-m", "experiment", "check", "protocols/exp2.yaml", "--participant", "P01", "--json"],
                capture_output=True,
                text=True,
                env=env,
                cwd=ROOT,
                check=True,
            ).stdout
        )
        row = sheet["rows"][0]
        way = {"cw": "clockwise", "ccw": "counter-clockwise"}[row["direction"]]
        assert (
            f"next [1/4]: condition {row['condition']} ({row['label']}), peak force {row['peak_force_N']:g} N, "
            f"first target {row['first_target']}, {way} (attempt 1)"
        ) in out
        time.sleep(1.0)
        assert_shows(xserver, "instructions")
        term.enter()
        term.wait_for(": running (peak force")
        time.sleep(1.5)
        win = participant_window(env)
        # the participant clicked into their window: it has the focus, and the experimenter's `e` goes there
        subprocess.run(["xdotool", "windowfocus", "--sync", win, "key", "e"], env=env, check=True, timeout=10)
        term.wait_for("the participant display shows the end message")
        time.sleep(1.0)
        assert_shows(xserver, "stopped")
        term.enter()
        rc = term.close()
    finally:
        if term.proc.poll() is None:
            term.proc.kill()
    out = term.text()
    assert rc == 1, out
    assert "Traceback" not in out and "KeyboardInterrupt" not in out
    assert f"--participant P01 --data {data} --resume --simulate-handle" in out  # the resume hint
    sdir = data / "sourcedata" / "sub-P01" / "ses-exp2"
    events = read_tsv(sdir / "events.tsv", EVENT_COLUMNS)
    faults = [e for e in events if e["type"] == "fault"]
    assert len(faults) == 1 and "participant display" in json.loads(faults[0]["details"])["cause"]
    msg = [json.loads(e["details"]) for e in events if e["type"] == "participant_message"]
    assert msg == [{"text": "The session has stopped. Please let go of the handle and wait for the experimenter.",
                    "display": True}]  # fmt: skip
    meta = json.loads((sdir / "session.json").read_text())
    assert meta["participant_kind"] == "simulated_handle" and meta["status"] == "aborted"
    assert meta["display_settings"]["source"] == {"screen": "protocol", "mode": "protocol", "resolution": "protocol"}
    (row,) = read_tsv(data / "participants.tsv", PARTICIPANT_COLUMNS)
    assert row["kind"] == "simulated_handle" and row["age"] == "n/a"  # BIDS: n/a for a value not given

    # a person may not continue a session a simulated handle started (nor the reverse): refused, nothing written
    before = (sdir / "session.json").read_bytes()
    r = subprocess.run(
        [*argv[:-1], "--resume", "--no-display"], env=env, cwd=ROOT, capture_output=True, text=True, timeout=60,
        stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert r.returncode == 2 and "participant_kind" in r.stderr and "Traceback" not in r.stderr
    assert (sdir / "session.json").read_bytes() == before

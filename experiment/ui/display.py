"""The participant display process, and the protocol process's handle on it.

``run_display(shm_name, inbox, outbox, config)`` is the process entry. Each frame (``config.fps``, 60 Hz) it
drains the inbox without waiting, reads one seqlock snapshot of the loop's
:class:`~experiment.rt.shared_state.SharedState` (a reader never delays the writer; if the snapshot is busy the
last one is drawn again), handles pygame input, draws the current screen and flips. It only ever reads the
shared block, so whatever it does (stall, crash, SIGKILL) the 1 kHz loop is unaffected.

Inbox commands (dicts, from the protocol process)::

    {"cmd": "screen", "screen": "instructions" | "pause" | "text", "title": str, "text": str, "footer": str}
    {"cmd": "screen", "screen": "game", "geometry": {"n_targets": 8, "radius_m": 0.1, ...}, "caption": str}
    {"cmd": "screen", "screen": "exp1", "caption": str}
    {"cmd": "screen", "screen": "blank"}
    {"cmd": "questionnaire", "id": any, "instrument": id | path | Instrument dict,
     "order": [item ids] | None, "flipped": {item: bool} | None, "seed": int | None}
    {"cmd": "screenshot", "path": str}      # save the next drawn frame as PNG (never overwrites a file)
    {"cmd": "quit"}

Outbox messages (dicts): ``ready`` (pid, driver, size), ``alive`` heartbeats every ``HEARTBEAT_S`` (with frame
statistics), ``answers`` (id, instrument, answers = [Answer.to_dict()], submitted_s, refused), ``key`` (keys
pressed outside questionnaires), ``close_requested`` (window close, ignored), ``screenshot``, ``error``, ``bye``.

:class:`DisplayProcess` starts it (multiprocessing, spawn), watches the heartbeat and the exit code, and offers
``ask()`` which returns None when the display died so the caller falls back to
:func:`experiment.ui.terminal.ask_terminal`.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import time
import traceback
from pathlib import Path
from typing import Any

from experiment.errors import UserError
from experiment.protocol.instruments import Instrument, load_instrument
from experiment.ui.answers import Answer, Presentation, plan
from experiment.ui.render import DisplayConfig, Renderer, load_display_config

HEARTBEAT_S = 0.1  # display -> protocol "alive" period (s)


def _get_nowait(inbox: Any) -> Any | None:
    """One message from a multiprocessing Queue or Connection, or None; never waits."""
    if inbox is None:
        return None
    if hasattr(inbox, "poll") and hasattr(inbox, "recv"):
        return inbox.recv() if inbox.poll() else None
    try:
        return inbox.get_nowait()
    except queue.Empty:
        return None


def _put(outbox: Any, msg: dict[str, Any]) -> None:
    """Send without waiting (a full or closed outbox drops the message rather than stall the display)."""
    if outbox is None:
        return
    try:
        if hasattr(outbox, "put_nowait"):
            outbox.put_nowait(msg)
        else:
            outbox.send(msg)
    except (queue.Full, OSError, ValueError, BrokenPipeError):
        pass


def _instrument(spec: Any) -> Instrument:
    if isinstance(spec, Instrument):
        return spec
    if isinstance(spec, dict):
        return Instrument.model_validate(spec)
    return load_instrument(str(spec))


class _Screen:
    """What the display currently shows (a command dict, and the questionnaire form when there is one)."""

    def __init__(self) -> None:
        self.cmd: dict[str, Any] = {"cmd": "screen", "screen": "blank"}
        self.form: Any = None
        self.request: Any = None
        self.renderer: Renderer | None = None  # a renderer with condition geometry, for the game screen
        self.sent = False  # the form's answers went out


class Display:
    """The display's state and one frame's work; :func:`run_display` paces ``step()`` at ``config.fps``.

    Usable in-process (tests, headless tools): ``d = Display(...); d.open(); while d.step(): ...; d.close()``.
    """

    def __init__(self, shm_name: str | None, inbox: Any, outbox: Any, config: dict[str, Any] | DisplayConfig) -> None:
        self.cfg = load_display_config(config)
        self.shm_name, self.inbox, self.outbox = shm_name, inbox, outbox
        self.scr = _Screen()
        self.state: dict[str, float] = {}
        self.outcomes: dict[int, int] = {}  # finished target index -> 1 hit / 2 miss, this condition
        self._prev: tuple[int, int, float | None] = (-1, 0, None)  # target, targets_done, condition
        self.shot: str | None = None
        self.frames, self.late, self.busy, self.draw_max, self.draw_sum = 0, 0, 0, 0.0, 0.0
        self.last_beat = -1e9
        self.reader: Any = None
        self.win: Any = None  # what every screen is drawn on, cfg.size
        self.out: Any = None  # the window's own surface (the whole screen in fullscreen)
        self.scale, self.offset, self.dst = 1.0, (0, 0), (0, 0)
        self.screen_index = 0  # the SDL display index the window opened on

    def open(self) -> None:
        """Initialise SDL, open the window on the chosen screen, attach to the shared state."""
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        cfg = self.cfg
        if cfg.video_driver:
            os.environ["SDL_VIDEODRIVER"] = cfg.video_driver
        import pygame

        pygame.display.init()
        pygame.font.init()
        n_disp = pygame.display.get_num_displays()
        screen = n_disp - 1 if cfg.screen == "last" else cfg.screen
        if screen >= n_disp:
            raise UserError(
                f"display: screen: index {screen} but only {n_disp} screen(s) found "
                "(use --screen last, or set display.screen in the lab config: docs/display.md)"
            )
        # fullscreen: the window takes the screen's own mode (no mode switch, which many X servers and drivers
        # refuse or get wrong); every screen is drawn at cfg.size on ``win`` and presented scaled to fit, aspect
        # kept, black bars (letterbox); mouse positions are mapped back to cfg.size
        if cfg.fullscreen:
            self.out = pygame.display.set_mode((0, 0), pygame.FULLSCREEN, display=screen)
            self.win = pygame.Surface(cfg.size) if self.out.get_size() != cfg.size else self.out
        else:
            self.out = self.win = pygame.display.set_mode(cfg.size, 0, display=screen)
        self.screen_index = screen
        self._fit()
        pygame.display.set_caption("pHRI study" + (" - PILOT" if cfg.pilot else ""))
        pygame.mouse.set_visible(False)
        self.renderer = Renderer(cfg)
        if self.shm_name:
            from experiment.rt.shared_state import SharedState

            self.reader = SharedState(self.shm_name)
        self.driver = pygame.display.get_driver()

    def _fit(self) -> None:
        """Where ``win`` (cfg.size) lands on the screen surface: scale factor and offset (px)."""
        (w, h), (W, H) = self.win.get_size(), self.out.get_size()
        self.scale = min(W / w, H / h)
        self.dst = (round(w * self.scale), round(h * self.scale))
        self.offset = ((W - self.dst[0]) // 2, (H - self.dst[1]) // 2)

    def to_canvas(self, pos: tuple[int, int]) -> tuple[int, int]:
        """A mouse position on the screen -> the drawing's pixel (cfg.size)."""
        return (round((pos[0] - self.offset[0]) / self.scale), round((pos[1] - self.offset[1]) / self.scale))

    def present(self) -> None:
        """Show the frame drawn on ``win``: as it is in window mode, scaled and letterboxed in fullscreen."""
        import pygame

        if self.out is not self.win:
            self.out.fill((0, 0, 0))
            self.out.blit(pygame.transform.smoothscale(self.win, self.dst), self.offset)
        pygame.display.flip()

    def close(self) -> None:
        import pygame

        if self.reader is not None:
            self.reader.close()
            self.reader = None
        pygame.display.quit()

    def _command(self, msg: Any, now: float) -> bool:
        """Apply one inbox command; False on quit."""
        import pygame

        from experiment.ui.questionnaire import Form

        if not isinstance(msg, dict) or "cmd" not in msg:
            raise ValueError(f"not a command: {msg!r}")
        c, scr = msg["cmd"], self.scr
        if c == "quit":
            return False
        if c == "screenshot":
            self.shot = str(msg["path"])
        elif c == "screen":
            scr.cmd, scr.form, scr.request = msg, None, None
            scr.renderer = self.renderer.with_geometry(**msg["geometry"]) if msg.get("geometry") else None
            pygame.mouse.set_visible(False)
        elif c == "questionnaire":
            inst = _instrument(msg["instrument"])
            pres = plan(inst, msg.get("seed"), msg.get("order"), msg.get("flipped"))
            scr.cmd, scr.request, scr.sent = msg, msg.get("id"), False
            scr.form = Form(inst, pres, self.win.get_size(), now, self.cfg.continuum_px)
            # input made before the page appeared must not answer it
            pygame.event.clear((pygame.MOUSEBUTTONDOWN, pygame.MOUSEBUTTONUP, pygame.MOUSEMOTION, pygame.KEYDOWN))
            pygame.mouse.set_visible(True)
        else:
            raise ValueError(f"unknown command {c!r}")
        return True

    def _read_state(self) -> None:
        """One seqlock snapshot (a few tries, else keep the last); track each finished target's outcome."""
        if self.reader is None:
            return
        snap = self.reader.snapshot(retries=5)
        if snap is None:
            self.busy += 1
            return
        self.state = snap
        prev_target, prev_done, prev_cond = self._prev
        cond, done = snap.get("condition"), int(snap.get("targets_done", 0))
        if cond != prev_cond or done < prev_done:
            self.outcomes = {}
        elif done > prev_done and prev_target >= 0:
            self.outcomes[prev_target] = int(snap.get("feedback", 0))
        self._prev = (int(snap.get("target", -1)), done, cond)

    def step(self, now: float | None = None) -> bool:
        """One frame: commands, input, state, draw, flip, screenshot, heartbeat. False once told to quit."""
        import pygame

        now = time.monotonic() if now is None else now
        scr = self.scr
        while (msg := _get_nowait(self.inbox)) is not None:
            try:
                if not self._command(msg, now):
                    return False
            except Exception as exc:  # a bad command is reported; the display keeps going
                _put(self.outbox, {"type": "error", "message": f"bad display command: {exc}", "fatal": False})
        for ev in pygame.event.get():
            mouse = (pygame.MOUSEBUTTONDOWN, pygame.MOUSEBUTTONUP, pygame.MOUSEMOTION)
            if self.out is not self.win and ev.type in mouse:
                ev = pygame.event.Event(ev.type, {**ev.dict, "pos": self.to_canvas(ev.pos)})
            if ev.type == pygame.QUIT:
                _put(self.outbox, {"type": "close_requested", "t": now})
            elif scr.form is not None and not scr.form.done:
                scr.form.handle(ev, now)
            elif ev.type == pygame.KEYDOWN:
                _put(self.outbox, {"type": "key", "key": pygame.key.name(ev.key), "t": now})
        if scr.form is not None and scr.form.done and not scr.sent:
            f = scr.form
            answers = [a.to_dict() for a in f.answers()]
            _put(self.outbox, {
                "type": "answers", "id": scr.request, "instrument": f.inst.id, "answers": answers,
                "submitted_s": round(f.submitted_at - f.onset, 6), "refused": f.refused,
                "skip_confirmed": f.skip_confirmed,
            })  # fmt: skip
            scr.sent = True  # a "thank you" page stays until the next command
        self._read_state()
        t0 = time.perf_counter()
        r, win, kind = self.renderer, self.win, scr.cmd.get("screen", "questionnaire")
        if scr.form is not None:
            if scr.form.done:
                r.text(win, "Thank you", "Please wait for the experimenter.")
            else:
                r.questionnaire(win, scr.form)
        elif kind == "game":
            (scr.renderer or r).game(win, self.state, self.outcomes, scr.cmd.get("caption", ""))
        elif kind == "exp1":
            r.exp1(win, self.state, scr.cmd.get("caption", ""))
        elif kind in ("instructions", "pause", "text"):
            r.text(win, scr.cmd.get("title", ""), scr.cmd.get("text", ""), scr.cmd.get("footer", ""))
        else:
            r.blank(win)
        self.present()
        dt = time.perf_counter() - t0
        self.draw_max, self.draw_sum, self.frames = max(self.draw_max, dt), self.draw_sum + dt, self.frames + 1
        if self.shot is not None:
            path, self.shot = Path(self.shot), None
            if path.exists():
                _put(self.outbox, {"type": "error", "message": f"{path}: exists, screenshot not saved", "fatal": False})
            else:
                path.parent.mkdir(parents=True, exist_ok=True)
                part = path.with_name(f".{path.stem}.partial{path.suffix or '.png'}")
                pygame.image.save(win, str(part))
                os.replace(part, path)  # readers never see a half-written file
                _put(self.outbox, {"type": "screenshot", "path": str(path)})
        if now - self.last_beat >= HEARTBEAT_S:
            self.last_beat = now
            _put(
                self.outbox,
                {"type": "alive", "t": now, "screen": "questionnaire" if scr.form else kind, **self.stats()},
            )
        return True

    def stats(self) -> dict[str, Any]:
        """Frame statistics so far (draw times in ms)."""
        return {
            "frames": self.frames, "late_frames": self.late, "busy_reads": self.busy,
            "draw_ms_max": round(self.draw_max * 1e3, 3),
            "draw_ms_mean": round(self.draw_sum / max(self.frames, 1) * 1e3, 3),
        }  # fmt: skip


def run_display(shm_name: str | None, inbox: Any, outbox: Any, config: dict[str, Any] | DisplayConfig) -> int:
    """Display process entry: open the window, then draw frames at ``config.fps`` until ``quit`` or the parent
    exits. Returns the exit code: 0 quit, 1 crashed (reported on the outbox), 2 could not start, 3 orphaned."""
    d = Display(shm_name, inbox, outbox, config)
    try:
        d.open()
    except Exception as exc:  # report why the display could not start (no X display, bad screen), then exit
        _put(outbox, {"type": "error", "message": f"display could not start: {exc}", "fatal": True})
        return 2
    _put(outbox, {
        "type": "ready", "pid": os.getpid(), "driver": d.driver, "size": d.win.get_size(),
        "window_size": d.out.get_size(), "screen": d.screen_index, "fullscreen": d.cfg.fullscreen,
    })  # fmt: skip
    ppid, period, code = os.getppid(), 1.0 / d.cfg.fps, 0
    next_frame = time.monotonic()
    try:
        while d.step():
            if os.getppid() != ppid:
                code = 3  # the protocol process is gone: nobody to show anything for
                break
            next_frame += period
            slack = next_frame - time.monotonic()
            if slack > 0:
                time.sleep(slack)
            else:
                d.late += 1
                if slack < -period:
                    next_frame = time.monotonic()
    except Exception:  # report, then exit non-zero: the protocol process falls back to the terminal
        _put(outbox, {"type": "error", "message": traceback.format_exc(limit=5), "fatal": True})
        code = 1
    _put(outbox, {"type": "bye", **d.stats()})
    d.close()
    return code


def _entry(shm_name: str | None, inbox: Any, outbox: Any, config: dict[str, Any]) -> None:
    import signal

    # Ctrl-C in the experimenter's terminal reaches the whole process group: the protocol process handles it
    # (e-stop, session aborted) and then tells this process to quit; here it must neither die nor print a traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise SystemExit(run_display(shm_name, inbox, outbox, config))


class DisplayUnavailable(RuntimeError):
    """The display process could not start (no X display, bad screen index, ...)."""


class DisplayProcess:
    """The protocol process's handle: start, command, watch (heartbeat + exit code), ask, stop.

    ``alive()`` is False once the process exited or its heartbeat is older than ``heartbeat_timeout_s``; the
    first time that happens ``death`` is set (``{"t", "exitcode", "heartbeat_age_s"}``) and an event is added to
    ``events`` for the session's events.tsv.
    """

    def __init__(
        self, config: dict[str, Any] | DisplayConfig, shm_name: str | None = None, heartbeat_timeout_s: float = 1.0
    ) -> None:
        self.config = load_display_config(config).model_dump()
        self.shm_name = shm_name
        self.timeout = heartbeat_timeout_s
        ctx = mp.get_context("spawn")  # a fresh interpreter: no SDL or loop state inherited through fork
        self.inbox = ctx.Queue()
        self.outbox = ctx.Queue()
        self.proc = ctx.Process(
            target=_entry, args=(shm_name, self.inbox, self.outbox, self.config), name="phri-display", daemon=True
        )
        self.last_beat: float | None = None
        self.stats: dict[str, Any] = {}
        self.events: list[dict[str, Any]] = []
        self.death: dict[str, Any] | None = None
        self._answers: dict[Any, dict[str, Any]] = {}
        self._keys: list[str] = []
        self._n = 0
        self.ready: dict[str, Any] = {}

    def start(self, timeout_s: float = 20.0) -> dict[str, Any]:
        """Start the process and wait for its ``ready`` message; raises DisplayUnavailable."""
        self.proc.start()
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            for m in self.poll():
                if m["type"] == "ready":
                    return m
                if m["type"] == "error" and m.get("fatal"):
                    self.proc.join(2.0)
                    raise DisplayUnavailable(m["message"])
            if not self.proc.is_alive():
                raise DisplayUnavailable(f"display process exited with code {self.proc.exitcode}")
            time.sleep(0.01)
        self.kill()
        raise DisplayUnavailable(f"display process not ready after {timeout_s:g} s")

    def send(self, msg: dict[str, Any]) -> None:
        if self.proc.is_alive():
            self.inbox.put(msg)

    def show(self, screen: str, **fields: Any) -> None:
        """Show a screen: ``show("game", geometry={...})``, ``show("pause", title=..., text=...)``."""
        self.send({"cmd": "screen", "screen": screen, **fields})

    def screenshot(self, path: str | Path) -> None:
        self.send({"cmd": "screenshot", "path": str(path)})

    def poll(self) -> list[dict[str, Any]]:
        """Drain the outbox (non-blocking); keeps the heartbeat, stats and answers."""
        out = []
        while True:
            try:
                m = self.outbox.get_nowait()
            except (queue.Empty, OSError, ValueError):
                break
            if m["type"] == "alive":
                self.last_beat = time.monotonic()
                self.stats = m
            elif m["type"] == "answers":
                self._answers[m["id"]] = m
            elif m["type"] == "key":
                self._keys.append(str(m["key"]))
            elif m["type"] == "ready":
                self.ready = m
            out.append(m)
        return out

    def take_keys(self) -> list[str]:
        """The pygame names of keys pressed on the participant window (outside questionnaires) since the last
        call, oldest first (``e``, ``space``, ``escape``, ...)."""
        self.poll()
        keys, self._keys = self._keys, []
        return keys

    def alive(self) -> bool:
        """False once the process has exited or its heartbeat went silent (records the death once)."""
        self.poll()
        age = None if self.last_beat is None else time.monotonic() - self.last_beat
        dead = not self.proc.is_alive() or (age is not None and age > self.timeout)
        if dead and self.death is None:
            self.proc.join(0.05)
            self.death = {"t": time.monotonic(), "exitcode": self.proc.exitcode, "heartbeat_age_s": age}
            self.events.append({"type": "display_died", **self.death})
        return not dead

    def ask(
        self, instrument: Instrument, presentation: Presentation, timeout_s: float | None = None
    ) -> dict[str, Any] | None:
        """Show a questionnaire and wait for its answers: ``{"answers": [Answer], "submitted_s", "refused"}``;
        None when the display died (or ``timeout_s`` passed) first, so the caller asks on the terminal instead."""
        self._n += 1
        req = self._n
        self.send(
            {
                "cmd": "questionnaire",
                "id": req,
                "instrument": instrument.model_dump(),
                "order": presentation.order,
                "flipped": presentation.flipped,
            }
        )
        t_end = None if timeout_s is None else time.monotonic() + timeout_s
        while t_end is None or time.monotonic() < t_end:
            self.poll()
            if req in self._answers:
                m = self._answers.pop(req)
                return {**m, "answers": [Answer.from_dict(a) for a in m["answers"]]}
            if not self.alive():
                return None
            time.sleep(0.01)
        return None

    def stop(self, timeout_s: float = 3.0) -> int | None:
        """Ask the process to quit; kill it if it does not within ``timeout_s``. Returns the exit code."""
        if self.proc.is_alive():
            self.inbox.put({"cmd": "quit"})
            self.proc.join(timeout_s)
        if self.proc.is_alive():
            self.kill()
        self.poll()
        return self.proc.exitcode

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(2.0)

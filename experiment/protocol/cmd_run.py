"""``phri run PROTOCOL --participant ID [--data DIR] [--device sim|can] [--resume] [--no-display]
[--answers FILE] [--simulate-participant]``: one participant's real session (see docs/running.md).

The RT loop runs in its own process (experiment.rt.process); the participant display in its own process when a
display is available (``DISPLAY`` set or ``SDL_VIDEODRIVER`` given) and not ``--no-display``, otherwise the
questionnaires are asked in this terminal. ``--answers`` (a ``phri-answers/1`` YAML/JSON file) and
``--simulate-participant`` (the task's simulated human on the sim device; answers from the response model unless
``--answers``) make a fully headless scripted run. Exit status: 0 completed, 1 faulted or e-stopped, 2 bad input,
130 / 143 after SIGINT / SIGTERM (session ``aborted``). ``PHRI_RT_REALTIME=0`` skips SCHED_FIFO/pinning/mlockall.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from experiment.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("protocol", help="protocol YAML file (schema phri-protocol/1, pilot: false)")
    parser.add_argument("--participant", required=True, metavar="ID", help="pseudonymous id, e.g. P07")
    parser.add_argument("--data", type=Path, default=Path("data"), help="study tree (default: data)")
    parser.add_argument("--device", choices=("sim", "can"), help="device backend (default: the protocol's)")
    parser.add_argument("--resume", action="store_true", help="continue the participant's unfinished session")
    parser.add_argument("--no-display", action="store_true", help="no participant display: terminal questionnaires")
    parser.add_argument("--answers", type=Path, metavar="FILE", help="scripted answers (phri-answers/1 YAML/JSON)")
    parser.add_argument(
        "--simulate-participant", action="store_true", help="attach the task's simulated human to the sim device"
    )


def display_available() -> bool:
    """True when SDL can open a window: an X display, or an explicitly chosen SDL video driver."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or os.environ.get("SDL_VIDEODRIVER"))


def display_config(protocol, pilot: bool) -> dict:  # noqa: ANN001 - a loaded protocol
    """The ui DisplayConfig mapping from the protocol's ``display`` block (hex colours -> RGB)."""
    d = protocol.display

    def rgb(h: str) -> tuple[int, int, int]:
        return (int(h[1:3], 16), int(h[3:5], 16), int(h[5:7], 16))

    c = d.colours
    cfg = {
        "width_px": d.resolution[0],
        "height_px": d.resolution[1],
        "fullscreen": d.mode == "fullscreen",
        "screen": d.screen,
        "fps": float(d.fps),
        "pixels_per_m": d.pixels_per_m,
        "pilot": pilot,
        "colours": {
            "background": rgb(c.background),
            "text": rgb(c.text),
            "cursor": rgb(c.cursor),
            "centre": rgb(c.start),
            "target": rgb(c.target),
            "highlight": rgb(c.active_target),
            "hit": rgb(c.hit),
            "miss": rgb(c.missed),
        },
    }
    if os.environ.get("SDL_VIDEODRIVER"):
        cfg["video_driver"] = os.environ["SDL_VIDEODRIVER"]
    if protocol.task == "targets":
        t = protocol.targets
        cfg.update(
            n_targets=t.n_targets,
            radius_m=t.radius_m,
            target_radius_m=t.target_radius_m,
            centre_radius_m=t.centre_radius_m,
        )
    return cfg


def sim_supervisor(backend: str) -> dict:
    """Supervisor overrides from ``PHRI_SIM_SUPERVISOR`` (a JSON mapping of SupervisorConfig fields, e.g.
    ``{"max_overruns": 100000, "max_stall_s": 5}`` for CI on an overloaded machine); honoured with the sim
    device only, refused with a real device."""
    import json

    text = os.environ.get("PHRI_SIM_SUPERVISOR", "").strip()
    if not text:
        return {}
    if backend != "sim":
        raise UserError("PHRI_SIM_SUPERVISOR: only honoured with the sim device; unset it for --device can")
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UserError(f"PHRI_SIM_SUPERVISOR: invalid JSON ({exc.msg})") from None
    if not isinstance(d, dict):
        raise UserError("PHRI_SIM_SUPERVISOR: expected a JSON object of supervisor settings")
    from experiment.rt.supervisor import SupervisorConfig

    SupervisorConfig.from_dict(d, where="PHRI_SIM_SUPERVISOR")
    return d


def run(args: argparse.Namespace) -> int:
    from experiment.protocol.console import Console
    from experiment.protocol.loader import load_protocol
    from experiment.protocol.ordering import Draws, draw
    from experiment.protocol.runner import (
        RTExecutor,
        ScriptedAnswers,
        SessionRunner,
        Signals,
        chain_config,
        device_settings,
        runsheet_text,
        simulated,
    )
    from experiment.rt.process import RTConfig
    from experiment.storage.ids import validate_participant_id
    from experiment.storage.session import Session, StudyTree

    proto = load_protocol(args.protocol)
    if proto.pilot:
        raise UserError(
            f"{args.protocol}: pilot: true: this is a pilot protocol; run it with `phri pilot` "
            "(pilot data go to a separate tree)"
        )
    pid = validate_participant_id(args.participant, where="--participant")
    scripted = ScriptedAnswers(args.answers) if args.answers is not None else None
    backend = args.device or proto.device.backend
    sim = None
    if args.simulate_participant:
        if backend == "can" and proto.device.can.interface != "virtual":
            raise UserError(
                f"--simulate-participant: needs the sim device or the virtual CAN bus "
                f"({args.protocol}: device.can.interface is {proto.device.can.interface!r})"
            )
        sim = simulated(proto, proto.seed, pid)
    sim_supervisor(backend)
    # every input is validated above: only now is the study tree touched (created on a first start)
    tree = StudyTree(args.data, pilot=False, create=not args.resume)
    sdir = tree.session_dir(pid, proto.experiment)
    if sdir.exists() and not args.resume:
        raise UserError(f"{sdir}: session exists; refusing to overwrite (use --resume to continue it)")
    if args.resume and not sdir.exists():
        raise UserError(f"{sdir}: no session to resume (start it without --resume)")
    draws = Draws.from_dict(Session.open(tree, pid, proto.experiment).draws) if args.resume else draw(proto, pid)
    dev = device_settings(proto, backend, draws.conditions[0])
    realtime = os.environ.get("PHRI_RT_REALTIME", "1") not in ("0", "false", "no")
    cfg = RTConfig(
        device=dev["device"],
        device_kw=dev["device_kw"],
        emulator=dev["emulator"],
        chain=chain_config(proto, draws.order[0]),
        supervisor=sim_supervisor(backend),
        realtime=realtime,
    )
    console = Console()
    console.say(runsheet_text(proto, pid, draws))
    signals = Signals().install()
    executor = display = None
    try:
        executor = RTExecutor(cfg, console)
        console.say(f"RT process {executor.info.get('pid')}: {executor.info.get('realtime_note', '')}")
        if not args.no_display and proto.display.enabled and display_available():
            from experiment.ui.display import DisplayProcess, DisplayUnavailable

            try:
                display = DisplayProcess(display_config(proto, False), shm_name=executor.state.name)
                display.start()
                executor.display = display
            except (DisplayUnavailable, UserError) as exc:
                console.say(f"display unavailable ({exc}); questionnaires on the terminal")
                display = None
        runner = SessionRunner(
            proto,
            tree,
            pid,
            executor,
            console,
            signals,
            resume=args.resume,
            scripted=scripted,
            sim=sim,
            display=display,
            extra={
                "device": {"backend": backend, **{k: v for k, v in dev.items() if k != "emulator"}},
                "realtime": executor.info.get("realtime"),
                "answers_file": None if scripted is None else {"path": str(scripted.path), "sha256": scripted.sha256},
                "display": display is not None,
            },
        )
        status, reason = runner.run()
    finally:
        if display is not None:
            display.stop()
        if executor is not None:
            executor.close()
        signals.restore()
    print(f"{sdir}: {status}" + (f" ({reason})" if reason else ""), file=sys.stderr)
    if status == "completed":
        return 0
    if status == "aborted" and signals.signum:
        return 128 + signals.signum
    return 1

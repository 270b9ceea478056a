"""``phri run PROTOCOL --participant ID ...``: one participant's real session (see docs/running.md).

The RT loop runs in its own process (experiment.rt.process); the participant display in its own process when a
display is available (``DISPLAY`` set or ``SDL_VIDEODRIVER`` given) and not ``--no-display``, otherwise the
questionnaires are asked in this terminal. Display settings (screen, mode, resolution) come from the protocol,
then the lab config file, then ``--screen/--display-mode/--resolution`` (experiment.ui.lab_config); they are not
part of the protocol hash. Who takes part is the session's *participant kind*: a person, ``--simulate-handle``
(the task's simulated human pushes the handle, a person answers), ``--simulate-answers`` (a person holds the
handle, the response model answers) or both (``--simulate-participant``); ``--answers FILE`` scripts the answers
(counted as simulated answers). The kind is stored in session.json and participants.tsv; ``--resume`` refuses
another kind. ``PHRI_RT_REALTIME=0`` skips SCHED_FIFO/pinning/mlockall.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from experiment.errors import UserError

EPILOG = """keys (while a condition runs, in the terminal or on the participant window):
  e, space, Esc   latch the e-stop: zero force at once, the condition and the session end "aborted"
  Enter           (between conditions) continue; during a break: end the break early
  Ctrl-C          the same as the e-stop, then exit 130 (SIGTERM: 143)

exit status:
  0    the session completed (or a stop rule ended it)
  1    a fault or the e-stop ended it (continue with --resume)
  2    bad input (one line naming the file and field); nothing recorded was changed
  130  SIGINT (Ctrl-C), 143 SIGTERM: the session is "aborted" (continue with --resume)

display settings: protocol < lab config (--lab-config, $PHRI_LAB_CONFIG, ~/.config/phri/lab.yaml) < options
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = EPILOG
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("protocol", help="protocol YAML file (schema phri-protocol/1, pilot: false)")
    parser.add_argument("--participant", required=True, metavar="ID", help="pseudonymous id, e.g. P07")
    parser.add_argument("--data", type=Path, default=Path("data"), help="study tree (default: data)")
    parser.add_argument("--device", choices=("sim", "can"), help="device backend (default: the protocol's)")
    parser.add_argument("--resume", action="store_true", help="continue the participant's unfinished session")
    parser.add_argument("--no-display", action="store_true", help="no participant display: terminal questionnaires")
    parser.add_argument("--screen", metavar="N|last", help="participant display screen index, or last")
    parser.add_argument("--display-mode", choices=("window", "fullscreen"), help="participant display mode")
    parser.add_argument("--resolution", metavar="WxH", help="participant display resolution, e.g. 1280x800")
    parser.add_argument("--lab-config", type=Path, metavar="FILE", help="per-machine settings (phri-lab/1 YAML)")
    parser.add_argument("--answers", type=Path, metavar="FILE", help="scripted answers (phri-answers/1 YAML/JSON)")
    parser.add_argument(
        "--simulate-handle", action="store_true", help="the task's simulated human pushes the handle (sim device)"
    )
    parser.add_argument(
        "--simulate-answers", action="store_true", help="the simulated participant's response model answers"
    )
    parser.add_argument(
        "--simulate-participant",
        action="store_true",
        help="both --simulate-handle and --simulate-answers (a fully simulated participant)",
    )
    parser.add_argument("--age", type=int, metavar="YEARS", help="demographics, first session only (optional)")
    parser.add_argument("--sex", choices=SEXES, help="demographics, first session only (optional)")
    parser.add_argument("--handedness", choices=HANDEDNESS, help="demographics, first session only (optional)")
    can = parser.add_argument_group(
        "CAN adapter (--device can; unset values come from CAN_INTERFACE/CAN_CHANNEL/CAN_BITRATE, then can.conf)"
    )
    can.add_argument("--can-interface", metavar="NAME", help="python-can interface: socketcan, pcan, kvaser, ...")
    can.add_argument("--can-channel", metavar="CH", help="adapter channel: can0, PCAN_USBBUS1, 0, ...")
    can.add_argument("--can-bitrate", type=int, metavar="BIT/S", help="bit rate, e.g. 1000000")
    can.add_argument("--can-config", type=Path, metavar="FILE", help="python-can config file instead of ~/can.conf")


def can_given_set(given: dict) -> dict:
    """The ``--can-*`` options that were given."""
    return {k: v for k, v in given.items() if v is not None}


SEXES = ("female", "male", "diverse")
HANDEDNESS = ("right", "left", "ambidextrous")


def ask_demographics(args: argparse.Namespace, console) -> dict:  # noqa: ANN001 - a Console
    """Age, sex and handedness for participants.tsv (all optional; never a name): the options given, and when
    the console is interactive the others asked once (empty = not given)."""
    out = {"age": args.age, "sex": args.sex, "handedness": args.handedness}
    if out["age"] is not None and not 1 <= out["age"] <= 120:
        raise UserError(f"--age: {out['age']} is not an age in years (1..120)")
    if not console.interactive:
        return out
    console.say("demographics for participants.tsv (optional; Enter skips; never names):")
    questions = (("age", "age in years", None), ("sex", "sex", SEXES), ("handedness", "handedness", HANDEDNESS))
    for key, text, choices in questions:
        while out[key] is None:
            console.out.write(f"  {text}{' (' + '/'.join(choices) + ')' if choices else ''}: ")
            console.out.flush()
            line = console.stdin.readline()
            if not line:
                break
            v = line.strip().lower()
            if not v:
                break
            if choices is None:
                if v.isdigit() and 1 <= int(v) <= 120:
                    out[key] = int(v)
            elif v in choices:
                out[key] = v
    return out


def display_available() -> bool:
    """True when SDL can open a window: an X display, or an explicitly chosen SDL video driver."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or os.environ.get("SDL_VIDEODRIVER"))


def display_config(protocol, lab_path: Path | None, cli: dict) -> tuple[dict, dict]:  # noqa: ANN001
    """The ui DisplayConfig mapping (protocol display, lab config, command line) and each setting's source."""
    from experiment.ui.lab_config import resolve_display
    from experiment.ui.render import from_protocol

    eff, src = resolve_display(protocol.display, lab_path, cli)
    over: dict = {
        "screen": eff["screen"],
        "fullscreen": eff["mode"] == "fullscreen",
        "width_px": eff["resolution"][0],
        "height_px": eff["resolution"][1],
    }
    if os.environ.get("SDL_VIDEODRIVER"):
        over["video_driver"] = os.environ["SDL_VIDEODRIVER"]
    targets = protocol.targets if protocol.task == "targets" else None
    cfg = from_protocol(protocol.display, targets, pilot=False, **over)
    return cfg.model_dump(), {"settings": {**eff, "resolution": list(eff["resolution"])}, "source": src}


def sim_supervisor(backend: str, emulated: bool = False) -> dict:
    """Supervisor overrides from ``PHRI_SIM_SUPERVISOR`` (a JSON mapping of SupervisorConfig fields, e.g.
    ``{"max_overruns": 100000, "max_stall_s": 5}`` for CI on an overloaded machine); honoured with simulated
    devices only (the sim device, or ``can`` on an emulated interface), refused with a real device."""
    import json

    text = os.environ.get("PHRI_SIM_SUPERVISOR", "").strip()
    if not text:
        return {}
    if backend != "sim" and not emulated:
        raise UserError("PHRI_SIM_SUPERVISOR: only honoured with a simulated device; unset it for a real CAN device")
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
    from experiment.humans.participant import simulated
    from experiment.protocol.answers_file import ScriptedAnswers
    from experiment.protocol.console import Console
    from experiment.protocol.executors import RTExecutor, device_settings
    from experiment.protocol.loader import load_protocol
    from experiment.protocol.ordering import Draws, draw
    from experiment.protocol.runner import SessionRunner, chain_config, runsheet_text
    from experiment.protocol.signals import Interrupted, Signals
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
    can_given = {"interface": args.can_interface, "channel": args.can_channel, "bitrate": args.can_bitrate}
    if backend != "can" and (any(v is not None for v in can_given.values()) or args.can_config is not None):
        raise UserError("--can-interface/--can-channel/--can-bitrate/--can-config: only with --device can")
    if backend == "can":  # a real adapter that cannot be opened: one line, exit 2, before anything is written
        from experiment.devices.can_device import EMULATED_INTERFACES, open_bus, resolve_bus_config

        kw = resolve_bus_config({**proto.device.can.given(), **can_given_set(can_given)}, args.can_config)
        if kw["interface"] not in EMULATED_INTERFACES:
            open_bus(kw).shutdown()
        elif kw["interface"] == "udp_multicast":  # the emulated device's own process needs a private namespace
            from experiment.devices.netns import NetnsUnavailable, available

            why = available()
            if why is not None:
                raise NetnsUnavailable(why)
    from experiment.protocol.runner import participant_kind
    from experiment.ui.lab_config import default_lab_config_path, parse_resolution, parse_screen

    sim_handle = args.simulate_handle or args.simulate_participant
    sim_answers = args.simulate_answers or args.simulate_participant
    kind = participant_kind(sim_handle, sim_answers or scripted is not None)
    if sim_handle or sim_answers:
        simulated(proto, proto.seed, pid)  # simulated_participant validated before the tree is touched
    # only now is the study tree touched (created on a first start; a resume needs an existing one)
    tree = StudyTree(args.data, pilot=False, create=not args.resume)
    sdir = tree.session_dir(pid, proto.experiment)
    if sdir.exists() and not args.resume:
        raise UserError(f"{sdir}: session exists; refusing to overwrite (use --resume to continue it)")
    if args.resume and not sdir.exists():
        raise UserError(f"{sdir}: no session to resume (start it without --resume)")
    if args.resume:
        stored = Session.open(tree, pid, proto.experiment)
        if stored.meta.get("participant_kind", "person") != kind:  # refused before anything is written
            raise UserError(
                f"{stored.json_path}: participant_kind: the session was started as "
                f"{stored.meta.get('participant_kind', 'person')!r}, not {kind!r}; refusing to resume it with "
                "another kind of participant"
            )
        draws = Draws.from_dict(stored.draws)
    else:
        draws = draw(proto, pid)
    dev = device_settings(proto, backend, draws.conditions[0], can_given=can_given, can_config=args.can_config)
    emulated = dev["emulator"] is not None
    sim = None
    if sim_handle and backend == "can" and not emulated:
        raise UserError(
            f"--simulate-handle: needs the sim device or an emulated CAN device (interface virtual or "
            f"udp_multicast; resolved: {dev['device_kw'].get('interface')!r})"
        )
    if sim_handle or sim_answers:
        sim = simulated(proto, proto.seed, pid)
    cli_display = {
        "screen": None if args.screen is None else parse_screen(args.screen, "--screen"),
        "mode": args.display_mode,
        "resolution": None if args.resolution is None else parse_resolution(args.resolution, "--resolution"),
    }
    lab_path = args.lab_config or default_lab_config_path()
    if lab_path is not None and not Path(lab_path).is_file():
        raise UserError(f"{lab_path}: lab config not found")
    disp_cfg, disp_src = display_config(proto, lab_path, cli_display)
    realtime = os.environ.get("PHRI_RT_REALTIME", "1") not in ("0", "false", "no")
    cfg = RTConfig(
        device=dev["device"],
        device_kw=dev["device_kw"],
        emulator=dev["emulator"],
        chain=chain_config(proto, draws.order[0]),
        supervisor=sim_supervisor(backend, emulated),
        realtime=realtime,
    )
    console = Console()
    console.say(runsheet_text(proto, pid, draws))
    console.say(f"participant kind: {kind}")
    demographics = {}
    if not args.resume and tree.participant_row(pid) is None and kind == "person":
        demographics = ask_demographics(args, console)
    signals = Signals().install()
    executor = display = None
    status, reason = "faulted", "did not start"
    try:
        executor = RTExecutor(cfg, console)
        where = dev["device_kw"].get("interface", "") if backend == "can" else "simulated device, no hardware"
        console.say(f"device backend: {backend} ({where})")
        console.say(f"RT process {executor.info.get('pid')}: {executor.info.get('realtime_note', '')}")
        if not args.no_display and proto.display.enabled and display_available():
            from experiment.ui.display import DisplayProcess, DisplayUnavailable

            try:
                display = DisplayProcess(disp_cfg, shm_name=executor.state.name)
                ready = display.start()
                executor.display = display
                st = disp_src["settings"]
                console.say(
                    f"participant display: screen {ready.get('screen')} ({st['screen']}), {st['mode']}, "
                    f"{st['resolution'][0]}x{st['resolution'][1]} shown at "
                    f"{'x'.join(str(v) for v in ready.get('window_size', ready.get('size', ())))}"
                )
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
            sim_handle=sim_handle,
            sim_answers=sim_answers,
            demographics=demographics,
            extra={
                "device": {"backend": backend, **{k: v for k, v in dev.items() if k != "emulator"}},
                "realtime": executor.info.get("realtime"),
                "answers_file": None if scripted is None else {"path": str(scripted.path), "sha256": scripted.sha256},
                "display": display is not None,
                "display_settings": disp_src if display is not None else None,
            },
        )
        status, reason = runner.run()
        if display is not None and display.alive() and signals.reason is None:
            try:
                with signals.interruptible():
                    console.wait_for_experimenter("the participant display shows the end message; Enter closes it")
            except Interrupted:
                pass  # the session is already closed; Ctrl-C here only closes the display
    finally:
        if display is not None:
            display.stop()
        if executor is not None:
            executor.close()
        signals.restore()
    print(f"{sdir}: {status}" + (f" ({reason})" if reason else ""), file=sys.stderr)
    if status != "completed":
        print(
            f"to continue: phri run {args.protocol} --participant {pid} --data {args.data} --resume"
            + (" --simulate-handle" if sim_handle else "")
            + (" --simulate-answers" if sim_answers else "")
            + (f" --answers {args.answers}" if args.answers else ""),
            file=sys.stderr,
        )
    if status == "completed":
        return 0
    if status == "aborted" and signals.signum:
        return 128 + signals.signum
    return 1

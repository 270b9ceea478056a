"""``phri bench loop``: the 1 kHz loop in real time against an empty loop in the same run, and virtual-time speed.

Method (issue 3). One RT process (:mod:`experiment.rt.process`, SCHED_FIFO and CPU pinning when permitted, with
the fallback printed) runs, in this order:

1. **baseline**: the empty loop -- the same clock (absolute deadlines, sleep + short spin) and statistics, no work;
2. **full**: both axes under MPC (the experiments' chain, MPC at 10 ms), the ``can`` backend against the firmware
   emulator (``mode="realtime"``) in its own process on python-can's ``udp_multicast`` bus inside a private
   loopback-only network namespace (:mod:`experiment.devices.netns`; root, or run under ``unshare -rn``),
   recording on (trace into a temporary directory, writer thread, fsync at the end), a simulated human pushing
   above the force limit;

while a separate process reads the shared state at 60 Hz like the display. Then, in this process, the same loop
in **virtual time** with the ``sim`` backend: ticks per second of wall time / 1000 = ``virtual_time_factor``.

Lateness is measured at the start of each tick against its absolute deadline; a stalled period that is skipped
counts as a late tick (the fractions are over deadlines). Then the per-stage cost of the full run's ticks
(:data:`experiment.rt.loop.STAGES`), the tick body (busy) p99, and ``phri bench controller``'s daqp measurement
repeated in this run (:func:`controller_p99`) so the loop's MPC solve p99 is compared on the same machine state:
back to back (hot caches, the target's reference) and paced at the loop's MPC period with sleeps in between (what
a solve costs here after 10 ms of other work; the loop/paced ratio is what the loop itself adds).
Last, a whole Exp 2 pilot session in virtual time (:func:`session_virtual_time`: the calibrated simulated
participant, as ``phri pilot`` runs it). Targets: full ``frac_late_0p5ms`` <= 1.5 x baseline and < 0.5 % absolute;
busy p99 <= 300 us; loop solve p99 <= 1.5 x the bench's; ``virtual_time_factor`` (the Exp 2 chain, the bench's
human) and ``virtual_time_factor_session`` (the whole session) >= 20. ``--json`` adds ``busy_p99_us``,
``span_p99_us`` (the tick body and the stage ``after``), ``busy_p99_us_mpc_ticks`` / ``busy_p99_us_other_ticks``
(busy p99 over the ticks that applied an MPC solve / the others), ``stages``
(name -> p50_us/p99_us/mean_us), ``solve_p99_us_bench``, ``solve_p99_us_bench_paced``,
``commands_late_split`` (:func:`late_after_solves`) and ``virtual_time_factor_session`` to the keys of
:data:`KEYS`.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path
from typing import Any

KEYS = ("ticks", "frac_late_0p5ms", "frac_late_1ms", "solve_p99_us", "frac_ticks_late_0p5ms", "skipped")


class BenchHuman:
    """Picklable scripted human: pushes of up to 20 N (above the 12.5 N limit) on both axes, rests in between."""

    def force(self, t: float, p: Any, v: Any, out: Any) -> None:
        phase = t % 2.0
        out[0] = 20.0 * math.sin(math.pi * (phase - 0.2) / 0.7) if 0.2 <= phase < 0.9 else 0.0
        out[1] = -15.0 * math.sin(math.pi * (phase - 1.1) / 0.6) if 1.1 <= phase < 1.7 else 0.0


def _display_reader(name: str, seconds: float, q: Any) -> None:
    """The display's access pattern: a consistent snapshot of the shared state at 60 Hz."""
    from experiment.rt.shared_state import SharedState

    st = SharedState(name)
    n = misses = 0
    end = time.monotonic() + seconds
    next_t = time.monotonic()
    while time.monotonic() < end:
        n += 1
        if st.snapshot() is None:
            misses += 1
        next_t += 1 / 60
        time.sleep(max(0.0, next_t - time.monotonic()))
    st.close()
    q.put({"snapshots": n, "misses": misses})


def virtual_time_factor(seconds: float) -> dict[str, float]:
    """Run the full loop (sim backend, real chain, in-memory recording) in virtual time; ticks/s of wall / rate."""
    from experiment.devices import open_device
    from experiment.rt.clock import VirtualClock
    from experiment.rt.recorder import Recorder
    from experiment.rt.rig import ConditionSpec, Rig, RigConfig

    dev = open_device("sim", human=BenchHuman(), seed=0)
    rig = Rig(RigConfig(chain={"mpc": {"budget_us": 1e9}}), device=dev)
    rig.start(ConditionSpec(limits={"force_N": 12.5}), Recorder(None))
    ticks = int(seconds * 1000)
    t0 = time.perf_counter()
    rig.run(VirtualClock(0.001), max_ticks=ticks)
    wall = time.perf_counter() - t0
    rig.stop()
    return {"ticks": ticks, "wall_s": wall, "factor": ticks / wall / 1000.0}


def session_virtual_time(pid: str = "P01", seed: int = 1) -> dict[str, float]:
    """A whole Exp 2 pilot session in virtual time, as ``phri pilot`` runs it (``protocols/exp2_pilot.yaml``: the
    calibrated simulated participant ``pid`` of ``seed``, its four conditions, questionnaires and session files,
    traces written and dropped as with ``--no-traces``) into a temporary pilot tree: simulated condition time over
    the wall time of the whole session (the modules imported before the clock starts)."""
    from experiment.protocol.cmd_pilot import pilot_participant
    from experiment.protocol.loader import load_protocol
    from experiment.resources import data_dir

    path = data_dir("protocols") / "exp2_pilot.yaml"
    proto = load_protocol(path)
    with tempfile.TemporaryDirectory(prefix="phri-bench-session-") as tmp:
        t0 = time.perf_counter()
        res = pilot_participant(str(path.resolve()), proto.sha256, tmp, pid, seed, False)
        wall = time.perf_counter() - t0
    if res["status"] != "completed":
        raise RuntimeError(f"bench session {pid}: {res['status']} ({res['reason']})")
    return {"sim_s": res["sim_s"], "wall_s": wall, "factor": res["sim_s"] / wall}


def late_after_solves(trace_stem: str) -> dict[str, float]:
    """Where a recorded run's ``CMD_LATE`` samples come from: the share of the commands sent in ticks that solved the
    MPC (``solve_us`` > 0) and in the other ticks that the device took a period late (the flag is on the next
    sample: that command missed the boundary)."""
    import numpy as np

    from experiment.devices.base import ST_CMD_LATE
    from experiment.storage.timeseries import read_timeseries

    df = read_timeseries(trace_stem)
    late = (df["status"].to_numpy().astype(np.int64) & ST_CMD_LATE) > 0
    solved = df["solve_us"].to_numpy() > 0
    late_next, solved_sent = late[1:], solved[:-1]
    n_s, n_o = int(solved_sent.sum()), int((~solved_sent).sum())
    return {
        "solving_ticks": n_s,
        "late_share_solving": float(late_next[solved_sent].sum() / n_s) if n_s else 0.0,
        "other_ticks": n_o,
        "late_share_other": float(late_next[~solved_sent].sum() / n_o) if n_o else 0.0,
    }


def controller_p99(ticks: int = 3000, pace_s: float = 0.0) -> dict[str, float]:
    """``phri bench controller``'s daqp measurement (both axes per tick, recorded closed-loop inputs), here, under
    the loop's settings for the calling thread (:func:`experiment.rt.realtime.rt_section`); ``pace_s`` > 0: one
    solve per ``pace_s`` (s), sleeping in between, as the loop solves (its MPC period)."""
    from experiment.bench.controller import bench_params, record_sequence, time_backend
    from experiment.rt.realtime import rt_section

    seq = record_sequence(ticks)
    with rt_section():
        r = time_backend(bench_params(), seq, pace_s=pace_s)
    return {"p50_us": r["p50_us"], "p99_us": r["p99_us"], "ticks": ticks}


def _ratio(num: float, den: float) -> float:
    """``num / den`` of two same-run figures; 1.0 when both are zero (nothing late in either), inf for x / 0."""
    if den > 0:
        return num / den
    return 1.0 if num == 0 else math.inf


def stage_table(stages: dict[str, dict[str, float]]) -> str:
    """The per-stage cost of one tick (us): p50 / p99 over the ticks, mean per tick (``mpc``: percentiles over
    the solving ticks, mean amortised over all ticks)."""
    lines = [f"{'stage':<11}{'p50 us':>8}{'p99 us':>8}{'mean us':>9}   (full run, per tick)"]
    from experiment.rt.loop import BODY_STAGES

    body = {k: v for k, v in stages.items() if k in BODY_STAGES}
    for name, st in body.items():
        lines.append(f"{name:<11}{st['p50_us']:8.1f}{st['p99_us']:8.1f}{st['mean_us']:9.1f}")
    total = sum(st["mean_us"] for st in body.values())
    lines.append(f"{'sum':<11}{'':>8}{'':>8}{total:9.1f}   (the tick body)")
    for name, st in stages.items():
        if name not in BODY_STAGES:
            lines.append(
                f"{name:<11}{st['p50_us']:8.1f}{st['p99_us']:8.1f}{st['mean_us']:9.1f}   (after the tick body: the "
                "device's after_tick, off the sample-to-command path)"
            )
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=60.0, help="length of each real-time run (s); default 60")
    p.add_argument("--json", type=Path, help="write the results as JSON")
    p.add_argument("--backend", choices=("can", "sim"), default="can", help="device backend of the full run")
    p.add_argument("--no-realtime", action="store_true", help="do not ask for SCHED_FIFO / pinning / mlockall")
    p.add_argument("--virtual-seconds", type=float, default=None, help="virtual-time run length (default 10 s)")
    p.add_argument(
        "--display",
        action="store_true",
        help="add a third run with the real participant display process (game screen at 60 Hz; SDL's dummy "
        "driver when there is no X display) to compare the loop's lateness with the display running vs not",
    )
    p.add_argument("--lsl", action="store_true", help="add a run with LSL outlets on (experiment.bench.lsl_run)")
    p.add_argument(
        "--idle-poll",
        choices=("auto", "on", "off"),
        default="auto",
        help="idle-class pollers on the real-time CPUs (experiment.rt.idle_poll; RTConfig.idle_poll): auto (the "
        "default, as `phri run`) only where the kernel has no cpuidle driver, on, off",
    )
    p.add_argument(
        "--mpc",
        choices=("beside", "tick"),
        default="beside",
        help="beside (default, as the protocols run it): controller.mpc_delay_ticks 1, the MPC solves in its own "
        "process and the next tick applies it; tick: mpc_delay_ticks 0, the solve inside the tick that applies it",
    )


def _row(name: str, s: dict[str, Any]) -> str:
    return (
        f"{name:<9} {s['ticks']:>7d} {s.get('skipped', 0):>6d} {100 * s['frac_late_0p5ms']:>8.3f} "
        f"{100 * s.get('frac_ticks_late_0p5ms', 0.0):>8.3f} "
        f"{100 * s['frac_late_1ms']:>8.3f} {s['late_p99_ms']:>8.2f} {s['late_max_ms']:>8.1f} "
        f"{s['solve_p50_us']:>7.0f} {s['solve_p99_us']:>7.0f} {s['busy_p99_us']:>7.0f} {s['cpu_per_tick_us']:>7.1f}"
    )


def main(args: argparse.Namespace) -> int:
    from experiment.errors import UserError
    from experiment.rt.process import ConditionSpec, RTConfig, RTProcess

    if not args.seconds > 0:
        raise UserError(f"--seconds: must be > 0, got {args.seconds}")
    backend = args.backend
    notes: list[str] = []
    emulator = None
    device_kw: dict[str, Any] = {"seed": 0}
    if backend == "can":
        try:
            import experiment.devices.can_device  # noqa: F401
            import experiment.devices.firmware  # noqa: F401
        except ImportError as exc:
            notes.append(f"CAN backend not available ({exc}): falling back to the sim backend")
            backend = "sim"
    if backend == "can":  # the emulated device in its own process on udp_multicast (private network namespace)
        emulator = {"mode": "realtime", "seed": 0}
        device_kw = {"interface": "udp_multicast"}
    chain = {"mpc_delay_ticks": 1 if args.mpc == "beside" else 0}
    idle_poll = {"auto": None, "on": True, "off": False}[args.idle_poll]
    cfg = RTConfig(
        device=backend,
        device_kw=device_kw,
        emulator=emulator,
        realtime=not args.no_realtime,
        chain=chain,
        idle_poll=idle_poll,
    )
    seconds = float(args.seconds)
    ctx = mp.get_context("spawn")
    with tempfile.TemporaryDirectory(prefix="phri-bench-loop-") as tmp, RTProcess(cfg) as rt:
        print(
            f"loop benchmark: {seconds:g} s each at 1 kHz, backend {backend}, RT process pid {rt.pid}, MPC "
            + ("in its own process beside the loop (mpc_delay_ticks 1)" if args.mpc == "beside" else "in the tick")
        )
        print(rt.info["realtime_note"])
        q = ctx.Queue()
        reader = ctx.Process(target=_display_reader, args=(rt.state.name, 2 * seconds + 5, q), daemon=True)
        reader.start()
        rt.start_condition(ConditionSpec(condition=0, name="baseline", empty=True, duration_s=seconds))
        base = rt.wait_done(seconds + 60)
        spec = ConditionSpec(
            condition=1,
            name="full",
            trace=str(Path(tmp) / "bench"),
            human=BenchHuman(),
            limits={"force_N": 12.5},
            duration_s=seconds,
        )
        rt.start_condition(spec)
        full = rt.wait_done(seconds + 60)
        late_split = late_after_solves(spec.trace)
        with_display = None
        if args.display:
            with_display = _run_with_display(rt, spec, seconds, tmp)
        with_lsl = None
        if args.lsl:
            from experiment.bench.lsl_run import run_with_lsl

            with_lsl = run_with_lsl(cfg, spec, seconds, tmp)
        reader.join(10 + seconds)
        display = q.get(timeout=5) if not q.empty() else {"snapshots": 0, "misses": 0}
        if reader.is_alive():
            reader.terminate()
    vt_seconds = args.virtual_seconds if args.virtual_seconds is not None else min(10.0, max(2.0, seconds))
    vt = virtual_time_factor(vt_seconds)
    vt_session = session_virtual_time()
    bench_ctrl = controller_p99()
    mpc_period_s = round(full["ticks"] / max(full["solves"], 1)) * full["period_s"]  # the full run's MPC cadence
    paced_ctrl = controller_p99(ticks=500, pace_s=mpc_period_s)
    print()
    print(
        f"{'run':<9} {'ticks':>7} {'skip':>6} {'>0.5ms%':>8} {'tick>0.5':>8} {'>1ms%':>8} {'late99':>8} {'latemax':>8} "
        f"{'solve50':>7} {'solve99':>7} {'busy99':>7} {'cpu/tk':>7}"
    )
    print(
        f"{'':<9} {'':>7} {'':>6} {'':>8} {'%':>8} {'':>8} {'ms':>8} {'ms':>8} {'us':>7} {'us':>7} {'us':>7} {'us':>7}"
    )
    print("(>0.5ms% counts every skipped deadline of a stall as late; tick>0.5 counts the ticks that ran)")
    print(_row("baseline", base))
    print(_row("full", full))
    if with_display is not None:
        print(_row("+display", with_display))
    if with_lsl is not None:
        print(_row("+lsl", with_lsl))
        r = _ratio(with_lsl["frac_late_0p5ms"], full["frac_late_0p5ms"])
        print(f"+lsl/full late>0.5ms: {r:.2f}x (same run; inlet received {with_lsl['received']} samples)")
    ratio = _ratio(full["frac_late_0p5ms"], base["frac_late_0p5ms"])
    ok_ratio = full["frac_late_0p5ms"] <= 1.5 * base["frac_late_0p5ms"]
    ok_abs = full["frac_late_0p5ms"] < 0.005
    print(
        f"full/baseline late>0.5ms: {ratio:.2f}x (target <= 1.5x: {'met' if ok_ratio else 'NOT met'}); "
        f"absolute {100 * full['frac_late_0p5ms']:.3f} % (target < 0.5 %: {'met' if ok_abs else 'NOT met'})"
    )
    print(
        f"full run: {full.get('rows', 0)} rows recorded, {full.get('clips', 0)} limiter clips, "
        f"{full.get('overruns', 0)} overruns, fault {full.get('fault', 0)} {full.get('fault_cause', '')}".rstrip()
    )
    late_cmds = int(full.get("commands_late", 0))
    print(
        f"device: {late_cmds} of {full['ticks']} samples ({100 * late_cmds / max(full['ticks'], 1):.2f} %) made "
        "without the host's previous command (CMD_LATE: it came after the device's period boundary)"
    )
    print(
        f"  late: {100 * late_split['late_share_solving']:.1f} % of the commands of the "
        f"{late_split['solving_ticks']} ticks that solved the MPC, {100 * late_split['late_share_other']:.1f} % of "
        f"the other {late_split['other_ticks']} ticks' commands"
    )
    print(f"display reader: {display['snapshots']} snapshots at 60 Hz, {display['misses']} without a consistent copy")
    print()
    print(stage_table(full["stages"]))
    busy = full["busy_p99_us"]
    print(
        f"full tick body (busy) p99 {busy:.0f} us (target <= 300 us: {'met' if busy <= 300 else 'NOT met'}); "
        f"with the device's work after it (stage after) p99 {full['span_p99_us']:.0f} us"
    )
    print(
        f"  busy p99 on the {full['solves']} ticks that applied an MPC solve {full['busy_p99_us_mpc_ticks']:.0f} us, "
        f"on the other {full['ticks'] - full['solves']} ticks {full['busy_p99_us_other_ticks']:.0f} us"
    )
    solve_ratio = _ratio(full["solve_p99_us"], bench_ctrl["p99_us"])
    print(
        f"MPC solve p99 in the loop {full['solve_p99_us']:.0f} us vs `phri bench controller` p99 in this run "
        f"{bench_ctrl['p99_us']:.0f} us (its recorded QPs, both axes, {bench_ctrl['ticks']} ticks back to back under "
        f"the loop's real-time settings): {solve_ratio:.2f}x "
        f"(target <= 1.5x: {'met' if solve_ratio <= 1.5 else 'NOT met'})"
    )
    paced_ratio = _ratio(full["solve_p99_us"], paced_ctrl["p99_us"])
    print(
        f"  the bench's solves outside the loop, one per {mpc_period_s * 1e3:.0f} ms sleeping in between (as the loop "
        f"solves): p99 {paced_ctrl['p99_us']:.0f} us; loop/paced {paced_ratio:.2f}x (what the loop itself adds; "
        f"paced/back-to-back {paced_ctrl['p99_us'] / max(bench_ctrl['p99_us'], 1e-9):.2f}x: the machine's cold-cache "
        "cost)"
    )
    print(
        f"virtual time (sim backend): {vt['ticks']} ticks in {vt['wall_s']:.2f} s = {vt['factor']:.1f}x real time "
        f"(target >= 20x: {'met' if vt['factor'] >= 20 else 'NOT met'}; the Exp 2 chain with the bench's human)"
    )
    fs = vt_session["factor"]
    print(
        f"virtual time, a whole Exp 2 pilot session (P01 of exp2_pilot.yaml, the calibrated simulated participant): "
        f"{vt_session['sim_s']:.1f} s simulated in {vt_session['wall_s']:.2f} s = {fs:.1f}x real time "
        f"(target >= 20x: {'met' if fs >= 20 else 'NOT met'})"
    )
    for n in notes:
        print(f"note: {n}")
    if args.json:
        out = {k: full[k] for k in KEYS}
        out["baseline"] = {k: base[k] for k in KEYS}
        out["virtual_time_factor"] = vt["factor"]
        out["virtual_time_factor_session"] = fs
        out["busy_p99_us"] = full["busy_p99_us"]
        out["span_p99_us"] = full["span_p99_us"]
        out["busy_p99_us_mpc_ticks"] = full["busy_p99_us_mpc_ticks"]
        out["busy_p99_us_other_ticks"] = full["busy_p99_us_other_ticks"]
        out["commands_late"] = late_cmds
        out["commands_late_split"] = late_split
        out["stages"] = full["stages"]
        out["solve_p99_us_bench"] = bench_ctrl["p99_us"]
        out["solve_p99_us_bench_paced"] = paced_ctrl["p99_us"]
        out["backend"] = backend
        out["mpc"] = args.mpc
        out["seconds"] = seconds
        out["realtime"] = rt.info["realtime"]
        out["full"] = full
        out["baseline_full"] = base
        out["display"] = display
        if with_display is not None:
            out["with_display"] = {k: with_display[k] for k in KEYS}
        out["notes"] = notes
        args.json.write_text(json.dumps(out, indent=2, default=str) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")
    return 0


def _run_with_display(rt: Any, spec: Any, seconds: float, tmp: str) -> dict[str, Any]:
    """The full run again with the participant display process drawing the game from the shared state."""
    from dataclasses import replace

    from experiment.ui.display import DisplayProcess

    driver = None if os.environ.get("DISPLAY") else "dummy"
    disp = DisplayProcess({"video_driver": driver, "width_px": 1280, "height_px": 800}, shm_name=rt.state.name)
    disp.start()
    disp.show("game", geometry={"n_targets": 8, "radius_m": 0.06, "target_radius_m": 0.0075})
    try:
        rt.reset()  # a fault latched by the previous run (e.g. a VM stall) must not block this one
        rt.start_condition(replace(spec, condition=2, name="display", trace=str(Path(tmp) / "bench-display")))
        out = rt.wait_done(seconds + 60)
        disp.poll()
        out["display_frames"] = disp.stats
    finally:
        disp.stop()
    return out


def run(args: argparse.Namespace) -> int:
    """Entry point used by ``experiment.bench.cmd_bench``."""
    return main(args)

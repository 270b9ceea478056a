"""``phri bench codec``: the cost of one CAN frame on the host, per step, against cantools in the same run.

Method. For every frame of ``phri.dbc`` a realistic payload (mid-range signal values) is encoded and decoded
``--calls`` times with the compiled codec (:class:`experiment.devices.can_config.FrameCodec`, what the loop runs)
and with cantools (its ``reference_encode`` / ``reference_decode``, the tests' oracle), in rounds that alternate
the two (best-of-rounds median, in us per call). Then python-can's ``udp_multicast`` bus, the bus the emulated
device uses across processes, inside a private loopback-only network namespace (root or ``unshare -rn``;
skipped with the reason otherwise): ``send`` of a force command, and ``recv`` of a frame already queued on the
socket (the loop's case: the device's status frames arrive before the tick reads them), both in us per frame.
Figures are per call on this machine; print ``python -m timeit "sum(range(1000))"`` beside them.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from experiment.devices import can_config as cc


def per_call_us(fn: Callable[[], Any], calls: int) -> float:
    """Wall time of ``fn()`` per call (us), over ``calls`` calls in a row."""
    t0 = time.perf_counter_ns()
    for _ in range(calls):
        fn()
    return (time.perf_counter_ns() - t0) / 1e3 / calls


def mid_values(codec: cc.FrameCodec, frame_id: int) -> dict[str, float]:
    """A payload of mid-range physical values (quantised to the signal's step) for every signal but the CRC."""
    msg = codec.message(frame_id)
    out = {}
    for s in msg.signals[:-1]:
        v = float(s.minimum) + 0.37 * (float(s.maximum) - float(s.minimum))
        out[s.name] = round(v / s.scale) * s.scale if s.scale else v
    return out


def codec_table(calls: int, rounds: int) -> list[dict[str, Any]]:
    """Per frame: encode/decode us per call, compiled and through cantools (median over ``rounds``)."""
    codec = cc.FrameCodec()
    rows = []
    for m in codec.db.messages:
        fid, vals = m.frame_id, mid_values(codec, m.frame_id)
        data = codec.encode(fid, vals)
        assert data == codec.reference_encode(fid, vals)
        t: dict[str, list[float]] = {"enc": [], "enc_ref": [], "dec": [], "dec_ref": []}
        for _ in range(rounds):
            t["enc"].append(per_call_us(lambda: codec.encode(fid, vals), calls))  # noqa: B023 - used in this loop
            t["enc_ref"].append(per_call_us(lambda: codec.reference_encode(fid, vals), calls))  # noqa: B023
            t["dec"].append(per_call_us(lambda: codec.decode(fid, data), calls))  # noqa: B023
            t["dec_ref"].append(per_call_us(lambda: codec.reference_decode(fid, data), calls))  # noqa: B023
        rows.append({"frame": m.name, "id": fid, **{k: statistics.median(v) for k, v in t.items()}})
    return rows


def bus_costs(frames: int) -> dict[str, Any]:
    """udp_multicast ``send`` and ``recv`` (frame already queued) in us per frame, in a private namespace."""
    import can

    from experiment.devices import netns
    from experiment.devices.emulator_process import GROUP, PORT

    why = netns.available()
    if why is not None:
        return {"skipped": why}
    codec = cc.FrameCodec()
    payload = codec.encode(cc.ID_FORCE_CMD, mid_values(codec, cc.ID_FORCE_CMD))
    msg = can.Message(arbitration_id=cc.ID_FORCE_CMD, data=payload, is_extended_id=False)
    with netns.private_netns():
        kw = {"interface": "udp_multicast", "channel": GROUP, "port": PORT}
        with can.Bus(**kw) as tx, can.Bus(**kw) as rx:
            send_us = per_call_us(lambda: tx.send(msg), frames)
            time.sleep(0.05)  # every frame is on rx's socket now
            got = 0
            t0 = time.perf_counter_ns()
            while got < frames and rx.recv(timeout=0.1) is not None:
                got += 1
            recv_us = (time.perf_counter_ns() - t0) / 1e3 / max(got, 1)
    return {"send_us": send_us, "recv_us": recv_us, "frames": frames, "received": got}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--calls", type=int, default=2000, help="calls per timing (default 2000)")
    p.add_argument("--rounds", type=int, default=5, help="alternating rounds, median kept (default 5)")
    p.add_argument("--bus-frames", type=int, default=200, help="udp_multicast frames sent and received (default 200)")
    p.add_argument("--json", type=Path, help="also write the figures as JSON")


def run(args: argparse.Namespace) -> int:
    rows = codec_table(args.calls, args.rounds)
    print(f"CAN frame codec, us per call (median of {args.rounds} alternating rounds of {args.calls} calls)")
    print(f"{'frame':<18}{'id':>7}{'encode':>9}{'cantools':>10}{'decode':>9}{'cantools':>10}")
    for r in rows:
        print(f"{r['frame']:<18}{r['id']:>#7x}{r['enc']:9.1f}{r['enc_ref']:10.1f}{r['dec']:9.1f}{r['dec_ref']:10.1f}")
    bus = bus_costs(args.bus_frames)
    if "skipped" in bus:
        print(f"udp_multicast: skipped ({bus['skipped']})")
    else:
        print(f"udp_multicast (private namespace): send {bus['send_us']:.1f} us per frame, recv of a queued frame "
              f"{bus['recv_us']:.1f} us per frame ({bus['received']}/{bus['frames']} received)")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps({"codec": rows, "bus": bus}, indent=2) + "\n", encoding="utf-8")
    return 0

"""Run inside ``unshare -n`` (only ``lo``) with ``LSLAPICFG`` restricting liblsl to this machine (test_lsl.py):
an RT process with LSL on runs one Exp 2 condition (e-stop after 2.5 s of it); inlets opened before the
condition receive the state and the markers; everything received is written as JSON to ``argv[1]``, with the
recorded trace's path and the condition's t0 on the LSL clock."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pylsl

from experiment.protocol.loader import load_protocol
from experiment.protocol.ordering import draw, task_params
from experiment.rt.lsl import MARKER_STREAM, STATE_STREAM
from experiment.rt.process import ConditionSpec, RTConfig, RTProcess
from tests.paths import ROOT


class SteadyPush:
    def force(self, t, p, v, out) -> None:  # noqa: ANN001
        out[0], out[1] = 3.0, -2.0


def main(out_path: str) -> None:
    proto = load_protocol(ROOT / "protocols" / "exp2.yaml")
    cd = draw(proto, "P07").conditions[0]
    meta = {"participant": "P07", "protocol_sha256": proto.sha256}
    # a loaded test machine overruns without SCHED_FIFO: the supervisor tolerates it here (the e-stop is the fault)
    sup = {"max_overruns": 1_000_000, "max_stall_s": 5.0}
    cfg = RTConfig(realtime=False, device_kw={"seed": 1}, chain={"mpc": {"budget_us": 1e9}}, supervisor=sup, lsl=meta)
    trace = Path(out_path).with_name("cond-01_a")
    with RTProcess(cfg) as rt:
        streams = {}
        for name in (STATE_STREAM, MARKER_STREAM):
            found = pylsl.resolve_byprop("name", name, timeout=10.0)
            assert found, f"stream {name} not found"
            streams[name] = found[0]
        state = pylsl.StreamInlet(streams[STATE_STREAM], max_buflen=30)
        markers = pylsl.StreamInlet(streams[MARKER_STREAM], max_buflen=30)
        state.open_stream(timeout=10.0)
        markers.open_stream(timeout=10.0)
        info = state.info(timeout=5.0)
        desc = info.desc()
        ch = desc.child("channels").child("channel")
        labels, units = [], []
        while not ch.empty():
            labels.append(ch.child_value("label"))
            units.append(ch.child_value("unit"))
            ch = ch.next_sibling()
        task = {"experiment": proto.task_name, "params": task_params(proto, cd), "seed": 1}
        rt.start_condition(
            ConditionSpec(
                condition=1,
                name=cd.condition,
                trace=str(trace),
                human=SteadyPush(),
                limits={"force_N": 12.5},
                task=task,
                duration_s=5.0,
                meta=meta,
            )
        )
        rt.wait_running()
        samples, stamps, marks = [], [], []
        end = time.monotonic() + 2.5
        while time.monotonic() < end:
            chunk, ts = state.pull_chunk(timeout=0.1)
            samples += chunk
            stamps += ts
        rt.estop("button")
        done = rt.wait_done(20)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            chunk, ts = state.pull_chunk(timeout=0.1)
            samples += chunk
            stamps += ts
            m, mts = markers.pull_chunk(timeout=0.0)
            marks += [(json.loads(x[0]), t) for x, t in zip(m, mts, strict=True)]
    Path(out_path).write_text(
        json.dumps(
            {
                "labels": labels,
                "units": units,
                "participant": desc.child_value("participant"),
                "protocol_sha256": desc.child_value("protocol_sha256"),
                "samples": samples,
                "stamps": stamps,
                "markers": marks,
                "t0": done.get("t0_monotonic_s"),
                "trace": str(trace),
                "expected_sha": proto.sha256,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])

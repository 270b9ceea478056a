"""``phri bench loop --lsl``: the full run again in a second RT process with LSL outlets on and an inlet pulling
the state in this process, so the loop's lateness with LSL can be compared with the full run without it in the
same benchmark (the ratio is printed). Run it inside a loopback-only network namespace (``unshare -rn``) or with
an ``LSLAPICFG`` that keeps liblsl on this machine (``ResolveScope = machine``): LSL discovery multicasts."""

from __future__ import annotations

import threading
from dataclasses import replace
from pathlib import Path
from typing import Any


def run_with_lsl(cfg: Any, spec: Any, seconds: float, tmp: str) -> dict[str, Any]:
    """The timing summary of ``spec`` run by an RT process built from ``cfg`` with LSL on; ``received`` counts the
    state samples the inlet got."""
    from experiment.rt.lsl import STATE_STREAM, load_pylsl
    from experiment.rt.process import RTProcess

    pylsl = load_pylsl()
    lsl_cfg = replace(cfg, lsl={"participant": "P00", "protocol_sha256": "bench"})
    got = {"samples": 0}
    stop = threading.Event()
    with RTProcess(lsl_cfg) as rt:
        found = pylsl.resolve_byprop("name", STATE_STREAM, timeout=10.0)
        inlet = pylsl.StreamInlet(found[0], max_buflen=30) if found else None

        def pull() -> None:
            while inlet is not None and not stop.is_set():
                chunk, _ts = inlet.pull_chunk(timeout=0.2, max_samples=4096)
                got["samples"] += len(chunk)

        th = threading.Thread(target=pull, daemon=True)
        th.start()
        rt.start_condition(replace(spec, name="lsl", trace=str(Path(tmp) / "bench-lsl")))
        out = rt.wait_done(seconds + 60)
        stop.set()
        th.join(5)
    out["received"] = got["samples"]
    return out

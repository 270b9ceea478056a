"""``phri bench codec``: it times every frame of the DBC both ways and the udp_multicast bus (or says why not)."""

from __future__ import annotations

import json
from pathlib import Path

from experiment.cli import main
from experiment.devices import can_config as cc


def test_bench_codec_times_every_dbc_frame_and_the_bus(tmp_path: Path, capsys) -> None:
    out = tmp_path / "codec.json"
    assert main(["bench", "codec", "--calls", "20", "--rounds", "1", "--bus-frames", "20", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    names = [m.name for m in cc.FrameCodec().db.messages]
    assert [r["frame"] for r in doc["codec"]] == names
    assert all(r[k] > 0 for r in doc["codec"] for k in ("enc", "enc_ref", "dec", "dec_ref"))
    bus = doc["bus"]
    assert "skipped" in bus or (bus["received"] == bus["frames"] == 20 and bus["send_us"] > 0 < bus["recv_us"])
    text = capsys.readouterr().out
    assert all(n in text for n in names) and "udp_multicast" in text

"""The DBC message set: every frame round-trips over python-can's virtual bus, strict ranges, CRC, bus load."""

from __future__ import annotations

import itertools
import math
import uuid

import can
import numpy as np
import pytest

from experiment.devices import can_config as cc
from tests.paths import ROOT

_counter = itertools.count()


@pytest.fixture
def channel() -> str:
    return f"dbc-{next(_counter)}-{uuid.uuid4().hex[:8]}"


def _random_values(msg, rng: np.random.Generator) -> dict[str, float]:
    out = {}
    for s in msg.signals[:-1]:
        raw_lo = math.ceil(s.minimum / s.scale - 1e-9)
        raw_hi = math.floor(s.maximum / s.scale + 1e-9)
        out[s.name] = int(rng.integers(raw_lo, raw_hi + 1)) * s.scale
    return out


def test_dbc_ids_and_layout_match_the_code() -> None:
    db = cc.load_dbc()
    names = {m.frame_id: m.name for m in db.messages}
    assert names == {
        cc.ID_FAULT: "PHRI_Fault",
        cc.ID_REQUEST: "PHRI_Request",
        cc.ID_FORCE_CMD: "PHRI_ForceCmd",
        cc.ID_POSITION: "PHRI_Position",
        cc.ID_VELOCITY: "PHRI_Velocity",
        cc.ID_FORCE: "PHRI_Force",
        cc.ID_SAMPLE: "PHRI_Sample",
        cc.ID_HEARTBEAT: "PHRI_Heartbeat",
    }
    for m in db.messages:
        assert not m.is_extended_frame, m.name
        assert m.is_fd == (m.frame_id == cc.ID_SAMPLE), m.name
        assert m.length in cc.FD_LENGTHS if m.is_fd else m.length <= 8, m.name
    codec = cc.FrameCodec()
    # resolution asked for: sub-micrometre position over +-0.2 m, ~0.01 N force, +-300 N command
    assert codec.resolution(cc.ID_POSITION, "Px") < 1e-6
    assert codec.message(cc.ID_POSITION).get_signal_by_name("Px").maximum >= 0.2
    assert codec.resolution(cc.ID_FORCE, "Fx") <= 0.01
    assert codec.resolution(cc.ID_FORCE_CMD, "Fx") <= 0.01
    fx = codec.message(cc.ID_FORCE_CMD).get_signal_by_name("Fx")
    assert fx.minimum <= -300 and fx.maximum >= 300 and fx.unit == "N"
    # the raw integer range can represent the physical range (no silent overflow at the limits)
    for m in db.messages:
        for s in m.signals:
            bits = s.length - (1 if s.is_signed else 0)
            assert abs(s.maximum / s.scale) <= 2**bits - 1 + 1e-6, (m.name, s.name)


def test_the_fd_sample_frame_carries_the_classic_status_signals_unchanged() -> None:
    """PHRI_Sample is the three status frames in one: the same signals (but each frame's own Crc, and one Seq) at
    the same bit widths, scales, ranges and units, so the host's sample is the same whichever form arrives."""
    db = cc.load_dbc()
    fd = {s.name: s for s in db.get_message_by_frame_id(cc.ID_SAMPLE).signals[:-1]}
    classic = {s.name: s for fid in cc.STATUS_IDS for s in db.get_message_by_frame_id(fid).signals[:-1]}
    assert fd.keys() == classic.keys()
    for name, s in fd.items():
        c = classic[name]
        assert (s.length, s.is_signed, s.scale, s.offset, s.minimum, s.maximum, s.unit) == (
            c.length, c.is_signed, c.scale, c.offset, c.minimum, c.maximum, c.unit
        ), name  # fmt: skip


def test_every_frame_round_trips_over_the_virtual_bus(channel: str) -> None:
    codec = cc.FrameCodec()
    rng = np.random.default_rng(7)
    with (
        can.Bus(interface="virtual", channel=channel) as tx,
        can.Bus(interface="virtual", channel=channel) as rx,
    ):
        for msg in codec.db.messages:
            cases = [_random_values(msg, rng) for _ in range(20)]
            cases.append({s.name: s.minimum for s in msg.signals[:-1]})
            cases.append({s.name: s.maximum for s in msg.signals[:-1]})
            for values in cases:
                data = codec.encode(msg.frame_id, dict(values))
                assert len(data) == msg.length
                tx.send(can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False, is_fd=msg.is_fd))
                got = rx.recv(timeout=1.0)
                assert got is not None and got.arbitration_id == msg.frame_id and got.is_fd == msg.is_fd
                back = codec.decode(got.arbitration_id, got.data)
                for s in msg.signals[:-1]:
                    assert back[s.name] == pytest.approx(values[s.name], abs=abs(s.scale) / 2 + 1e-12), (
                        msg.name,
                        s.name,
                    )


def test_quantisation_is_half_a_step() -> None:
    codec = cc.FrameCodec()
    rng = np.random.default_rng(1)
    px = rng.uniform(-0.2, 0.2, 500)
    worst = 0.0
    for x in px:
        v = codec.decode(cc.ID_POSITION, codec.encode(cc.ID_POSITION, {"Px": float(x), "Py": 0.0, "Seq": 0}))
        worst = max(worst, abs(v["Px"] - x))
    assert worst <= 0.5e-7 + 1e-15
    assert worst > 0.1e-7  # really quantised, not passed through


@pytest.mark.parametrize("fx", [300.01, -300.5, 1e6, float("nan"), float("inf"), -float("inf")])
def test_out_of_range_command_is_refused_before_encoding(fx: float) -> None:
    codec = cc.FrameCodec()
    with pytest.raises(cc.FrameRangeError):
        codec.encode(cc.ID_FORCE_CMD, {"Fx": fx, "Fy": 0.0, "Counter": 1})
    with pytest.raises(cc.FrameRangeError):
        codec.encode(cc.ID_FORCE_CMD, {"Fx": 0.0, "Fy": fx, "Counter": 1})


def test_limits_are_accepted() -> None:
    codec = cc.FrameCodec()
    for f in (-300.0, 300.0, 0.0):
        v = codec.decode(cc.ID_FORCE_CMD, codec.encode(cc.ID_FORCE_CMD, {"Fx": f, "Fy": -f, "Counter": 255}))
        assert v["Fx"] == pytest.approx(f, abs=0.005) and v["Fy"] == pytest.approx(-f, abs=0.005)


def test_checksum_and_length_and_range_are_checked_on_decode() -> None:
    codec = cc.FrameCodec()
    good = codec.encode(cc.ID_POSITION, {"Px": 0.01, "Py": -0.02, "Seq": 17})
    codec.decode(cc.ID_POSITION, good)
    for i in range(len(good)):  # any single-bit flip is caught by the CRC
        for bit in range(8):
            bad = bytearray(good)
            bad[i] ^= 1 << bit
            with pytest.raises(cc.FrameError):
                codec.decode(cc.ID_POSITION, bytes(bad))
    with pytest.raises(cc.FrameError, match="data bytes"):
        codec.decode(cc.ID_POSITION, good[:-1])
    # the same payload under another id fails: the id is part of the CRC
    with pytest.raises(cc.FrameError, match="checksum"):
        codec.decode(cc.ID_VELOCITY, good)
    # out of range with a valid checksum: raw Px = 2^21 - 1 -> 0.2097 m > 0.2 m
    oor = codec.encode_raw(cc.ID_POSITION, {"Px": (1 << 21) - 1, "Py": 0, "Seq": 0})
    with pytest.raises(cc.FrameRangeError, match="Px"):
        codec.decode(cc.ID_POSITION, oor)


def test_crc8_known_vector() -> None:
    # CRC-8/SAE-J1850 check value of "123456789" is 0x4B; our CRC prefixes the 2 id bytes, so use id bytes
    # '1','2' (0x3231 little-endian) followed by "3456789".
    assert cc.crc8(0x3231, b"3456789") == 0x4B


def test_frame_bits() -> None:
    # 8-byte standard frame: 111 bits unstuffed (incl. 3-bit intermission), 135 worst case (24 stuff bits)
    assert cc.frame_bits_nominal(8) == 111
    assert cc.frame_bits_worst(8) == 135
    assert cc.frame_bits_worst(0) == 34 + 8 + 13
    with pytest.raises(ValueError):
        cc.frame_bits_worst(9)


def test_fd_frame_time() -> None:
    # 20-byte FD frame, 1 / 2 Mbit/s: 29 nominal bits + 198 data-phase bits (CRC-21, 7 fixed stuff bits) unstuffed;
    # worst case 45 dynamic stuff bits, 4 of them in the arbitration phase
    assert cc.fd_frame_time_us(20, 1_000_000, 2_000_000, worst=False) == pytest.approx(29 + 198 / 2)
    assert cc.fd_frame_time_us(20, 1_000_000, 2_000_000) == pytest.approx(33 + 239 / 2)
    # at one rate throughout, an FD frame with 8 bytes is longer than the classic one (the wider CRC field)
    assert cc.fd_frame_time_us(8, 1_000_000, 1_000_000) > cc.frame_bits_worst(8)
    with pytest.raises(ValueError):
        cc.fd_frame_time_us(9, 1_000_000, 2_000_000)


def test_bus_load_at_1kHz_fits_1Mbit() -> None:
    rows = cc.bus_load_table(period_s=0.001, bitrate=1_000_000)
    names = {r.name for r in rows}
    assert {"PHRI_ForceCmd", "PHRI_Position", "PHRI_Velocity", "PHRI_Force", "PHRI_Heartbeat"} == names
    worst = sum(r.load_worst for r in rows)
    assert 0.3 < worst < 0.6  # 53 % worst case at 1 kHz on 1 Mbit/s
    text = cc.format_bus_load()
    assert f"{100 * worst:.1f} %" in text
    fd = cc.bus_load_table(period_s=0.001, bitrate=1_000_000, sample_frame="fd")
    assert {r.name for r in fd} == {"PHRI_ForceCmd", "PHRI_Sample", "PHRI_Heartbeat"}
    assert sum(r.load_worst for r in fd) < 0.6 * worst  # one FD frame at 2 Mbit/s instead of three classic


def test_doc_quotes_the_computed_tables() -> None:

    doc = (ROOT / "docs" / "can-bus.md").read_text()
    assert cc.format_bus_load() in doc
    assert cc.format_bus_load(sample_frame="fd") in doc
    assert cc.format_frames() in doc

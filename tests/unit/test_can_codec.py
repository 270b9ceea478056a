"""The compiled CAN codec (experiment.devices.can_config.CompiledMessage) against cantools, the source of truth."""

from __future__ import annotations

import math
import random

import pytest

from experiment.devices import can_config as cc

CODEC = cc.FrameCodec()
IDS = sorted(CODEC.by_id)


def _values(rng: random.Random, frame_id: int, edge: bool) -> dict[str, float]:
    out = {}
    for g in CODEC.compiled[frame_id].checked:
        if g.integer:
            lo, hi = int(g.lo), int(g.hi)
            out[g.name] = (
                rng.choice((lo, hi, lo + 1, hi - 1, 0 if lo <= 0 <= hi else lo)) if edge else rng.randint(lo, hi)
            )
            continue
        if edge:  # the limits, zero, one step inside, and exact half steps (where rounding decides)
            k = rng.randint(-3, 3)
            out[g.name] = rng.choice((g.lo, g.hi, 0.0, g.lo + g.scale, g.hi - g.scale, (k + 0.5) * g.scale))
        else:
            out[g.name] = rng.uniform(g.lo, g.hi)
    return out


@pytest.mark.parametrize("frame_id", IDS, ids=[CODEC.by_id[i].name for i in IDS])
def test_encode_matches_cantools_on_random_and_edge_values(frame_id):
    rng = random.Random(frame_id)
    for n in range(3000):
        v = _values(rng, frame_id, edge=n % 3 == 0)
        assert CODEC.encode(frame_id, dict(v)) == CODEC.reference_encode(frame_id, dict(v)), v


@pytest.mark.parametrize("frame_id", IDS, ids=[CODEC.by_id[i].name for i in IDS])
def test_decode_matches_cantools_on_random_payloads(frame_id):
    rng = random.Random(1000 + frame_id)
    n_bytes = CODEC.by_id[frame_id].length
    checked = rejected = 0
    for n in range(3000):
        body = bytes(rng.getrandbits(8) for _ in range(n_bytes - 1))
        if n % 4 == 0:  # a valid frame from values (most random payloads are out of range)
            body = CODEC.reference_encode(frame_id, _values(rng, frame_id, edge=n % 8 == 0))[:-1]
        data = body + bytes([cc.crc8(frame_id, body)])
        try:
            ref = CODEC.reference_decode(frame_id, data)
        except cc.FrameRangeError:
            with pytest.raises(cc.FrameRangeError):
                CODEC.decode(frame_id, data)
            rejected += 1
            continue
        got = CODEC.decode(frame_id, data)
        assert got.keys() == ref.keys()
        for k, x in ref.items():
            assert got[k] == x and type(got[k]) is type(x), (k, got[k], x)
        checked += 1
    assert checked >= 700
    # a flipped CRC byte is rejected by both
    bad = data[:-1] + bytes([data[-1] ^ 0x01])
    for fn in (CODEC.decode, CODEC.reference_decode):
        with pytest.raises(cc.FrameError, match="checksum"):
            fn(frame_id, bad)
        with pytest.raises(cc.FrameError, match="data bytes"):
            fn(frame_id, data[:-2])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 300.01, -300.01])
def test_encode_refuses_what_cantools_refuses(bad):
    for fn in (CODEC.encode, CODEC.reference_encode):
        with pytest.raises(cc.FrameRangeError):
            fn(cc.ID_FORCE_CMD, {"Fx": bad, "Fy": 0.0, "Counter": 1})


def test_encode_raw_matches_cantools_unscaled():
    msg = CODEC.by_id[cc.ID_POSITION]
    raw = {"Px": (1 << 21) - 1, "Py": -5, "Seq": 4095}
    ref = bytearray(msg.encode({**raw, "Crc": 0}, scaling=False, padding=False, strict=False))
    ref[-1] = cc.crc8(cc.ID_POSITION, ref[:-1])
    assert CODEC.encode_raw(cc.ID_POSITION, raw) == bytes(ref)
    with pytest.raises(cc.FrameRangeError):  # beyond the DBC range: the receiver's range check catches it
        CODEC.decode(cc.ID_POSITION, bytes(ref))

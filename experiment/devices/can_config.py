"""The CAN message set of the handle (``phri.dbc``): a strict codec with CRC-8, and the bus-load arithmetic.

Every frame of ``phri.dbc`` has an 11-bit id and ends with a ``Crc`` byte:
CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xor-out 0xFF) over the two id bytes (little-endian) followed by the
preceding data bytes. All are classic CAN (at most 8 data bytes) except ``PHRI_Sample``, a CAN FD frame (20 bytes,
bit-rate switch) carrying a whole period's sample -- what the three classic status frames carry -- in one frame
(a device sends one form or the other, :class:`~experiment.devices.firmware.FirmwareEmulator` ``sample_frame``;
the host takes either). :class:`FrameCodec` encodes with cantools' strict range checks (an out-of-range or
non-finite value raises :class:`FrameRangeError` before anything reaches a bus) and decodes with the checks the
DBC implies (length, checksum, every signal inside its [min, max]); a bad frame raises :class:`FrameError`.

The per-tick work does not go through cantools: :class:`CompiledMessage` is generated once per message from the
cantools database (every signal's start bit, length, sign, scale, offset and range, all little-endian), so a
frame is one ``int.from_bytes`` plus a shift and a mask per signal. cantools stays the source of truth (the DBC is
parsed by it, and :meth:`FrameCodec.reference_encode` / :meth:`FrameCodec.reference_decode` are cantools itself);
``tests/unit/test_can_codec.py`` checks the compiled codec against cantools on many random and edge-value frames.

``python -m experiment.devices.can_config`` prints the frame table and the bus load at the device rate for both
sample forms (the numbers in ``docs/can-bus.md`` come from :func:`bus_load_table`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Literal

import cantools
from cantools.database.can import Database, Message

DBC_PATH = Path(__file__).with_name("phri.dbc")

# Frame ids (must match phri.dbc; checked by the tests).
ID_FAULT = 0x010
ID_REQUEST = 0x020
ID_FORCE_CMD = 0x040
ID_POSITION = 0x100
ID_VELOCITY = 0x101
ID_FORCE = 0x102
ID_SAMPLE = 0x110  # CAN FD
ID_HEARTBEAT = 0x701

STATUS_IDS = (ID_POSITION, ID_VELOCITY, ID_FORCE)  # the classic frames of one period's sample
SampleFrame = Literal["classic", "fd"]  # the sample as STATUS_IDS (classic CAN) or as ID_SAMPLE (one CAN FD frame)
SAMPLE_FRAMES: tuple[SampleFrame, ...] = ("classic", "fd")
FD_DATA_BITRATE = 2_000_000  # CAN FD data-phase bit rate assumed by the bus-load table (bit/s)
HOST_IDS = frozenset((ID_FORCE_CMD, ID_REQUEST))  # the frames the host sends (and the device takes)

# Device states (signal ``State``) and host requests (signal ``Request``).
STATE_INACTIVE, STATE_ACTIVE, STATE_ERROR = 0, 1, 2
REQ_NOP, REQ_ENABLE, REQ_DISABLE, REQ_RESET = 0, 1, 2, 3

SEQ_BITS = 12  # width of the Seq signal in the status frames
SEQ_MOD = 1 << SEQ_BITS


class FrameError(ValueError):
    """A received frame failed its length, checksum or range check (or has an unknown id)."""


class FrameRangeError(FrameError):
    """A value to encode, or a decoded value, lies outside its signal's [min, max] (or is not finite)."""


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc8(frame_id: int, data: bytes | bytearray | memoryview) -> int:
    """CRC-8/SAE-J1850 over ``frame_id`` (2 bytes, little-endian) then ``data``."""
    crc = 0xFF
    for b in (frame_id & 0xFF, (frame_id >> 8) & 0xFF):
        crc = _CRC_TABLE[crc ^ b]
    for b in data:
        crc = _CRC_TABLE[crc ^ b]
    return crc ^ 0xFF


@lru_cache(maxsize=4)
def load_dbc(path: str | Path = DBC_PATH) -> Database:
    """Load (once) and return the cantools database; ``strict`` rejects overlapping signals."""
    return cantools.database.load_file(str(path), strict=True)


@dataclass(frozen=True)
class _Limits:
    name: str
    lo: float
    hi: float
    tol: float  # half a quantisation step (the decoded value of the limit may round past it)


@dataclass(frozen=True)
class CompiledSignal:
    """One signal of a :class:`CompiledMessage`: bit field ``[start, start + length)`` of the little-endian
    payload integer; physical value = raw * scale + offset (``integer``: scale and offset are ints, values too)."""

    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    lo: float
    hi: float
    integer: bool

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1


class CompiledMessage:
    """A message of the DBC, compiled once from cantools for the per-tick encode/decode (see the module doc).

    The hot functions are Python source generated for this message and compiled once (:attr:`source`): one
    statement per signal and per CRC byte with every start bit, mask and sign bit a literal and every scale,
    offset and limit a name bound once, no loop and no per-call lookup of the signal table. They compute exactly
    what cantools does (the same rounding; ``tests/unit/test_can_codec.py`` compares them on many random and
    edge-value frames)."""

    def __init__(self, msg: Message) -> None:
        self.name = msg.name
        self.frame_id = msg.frame_id
        self.length = msg.length
        sigs = []
        for s in msg.signals:
            if s.byte_order != "little_endian" or s.is_float or s.is_multiplexer or s.multiplexer_ids:
                raise ValueError(f"{msg.name}.{s.name}: only little-endian integer signals are supported")
            integer = isinstance(s.scale, int) and isinstance(s.offset, int)
            lo = float(s.minimum) if s.minimum is not None else -math.inf
            hi = float(s.maximum) if s.maximum is not None else math.inf
            sigs.append(CompiledSignal(s.name, s.start, s.length, s.is_signed, s.scale, s.offset, lo, hi, integer))
        self.signals = tuple(sigs)
        self.checked = self.signals[:-1]  # all but the Crc byte
        self.source = self._generate()
        ns: dict[str, object] = {"T": _CRC_TABLE, "range_error": self._range_error, "bad_frame": self._bad_frame}
        for k, g in enumerate(self.checked):
            tol = g.scale / 2 if g.scale > 0 else -g.scale / 2
            ns |= {f"N{k}": g.name, f"S{k}": g.scale, f"O{k}": g.offset, f"LO{k}": g.lo, f"HI{k}": g.hi}
            ns |= {f"DLO{k}": g.lo - tol, f"DHI{k}": g.hi + tol}  # decode: the limit may round by half a step
        # the source holds integers and names of its own only; the DBC's text (names) and values are in ``ns``
        exec(compile(self.source, f"<phri.dbc {self.frame_id:#x}>", "exec"), ns)  # noqa: S102
        self.crc = ns["crc"]
        self.word = ns["word"]
        self.decode = ns["decode"]
        self.decode.__doc__ = """Physical values of a payload (and ``Crc``); FrameError on length or CRC,
        FrameRangeError outside [min, max] by more than half a quantisation step."""
        self.crc.__doc__ = "CRC-8 byte of a payload's first ``length - 1`` bytes (the frame id included)."
        self.word.__doc__ = """The payload (without CRC) as a little-endian integer for physical ``values``;
        FrameRangeError outside [min, max] / non-finite. Rounding as cantools: raw = round((value - offset) /
        scale), Python's round (half to even); exact when scale and offset are integers and the quotient whole."""

    def _generate(self) -> str:
        """The source of ``crc(data)``, ``word(values)`` and ``decode(data)`` for this message. Only integers
        (``int``: lengths, bit positions, masks, indices) are written into it; everything else the DBC says (signal
        names, scales, offsets, limits) is looked up by index (``N3``, ``S3``, ...) in the namespace the source is
        run in, so no text of a DBC file can become code."""
        n = int(self.length)
        crc = [f"    c = T[{int(_crc_id(self.frame_id))} ^ data[0]]"]
        crc += [f"    c = T[c ^ data[{i}]]" for i in range(1, n - 1)]
        src = ["def crc(data):", *crc, "    return c ^ 0xFF", "", "def word(values):", "    w = 0"]
        for k, g in enumerate(self.checked):
            start, mask = int(g.start), int(g.mask)
            src += [f"    v = values[N{k}]", f"    if not LO{k} <= v <= HI{k}:  # also taken for NaN"]
            src += [f"        raise range_error({k}, v, True)"]
            if g.integer:  # cantools' LinearIntegerConversion: exact when the quotient is whole
                src += [f"    q, r = divmod(v - O{k}, S{k})", f"    raw = round(q if r == 0 else (v - O{k}) / S{k})"]
            else:
                src += [f"    raw = round((v - O{k}) / S{k})"]
            src += [f"    w |= (raw & {mask}) << {start}" if start else f"    w |= raw & {mask}"]
        src += ["    return w", "", "def decode(data):", f"    if len(data) != {n}:", "        raise bad_frame(data)"]
        src += [*crc, f"    if c ^ 0xFF != data[{n - 1}]:", "        raise bad_frame(data)"]
        src += ["    w = int.from_bytes(data, 'little')"]
        for k, g in enumerate(self.checked):
            start, mask, sign = int(g.start), int(g.mask), 1 << (int(g.length) - 1)
            src += [f"    r = (w >> {start}) & {mask}" if start else f"    r = w & {mask}"]
            if g.signed:
                src += [f"    if r & {sign}:", f"        r -= {mask + 1}"]
            src += [f"    v{k} = r * S{k} + O{k}", f"    if v{k} < DLO{k} or v{k} > DHI{k}:"]
            src += [f"        raise range_error({k}, v{k}, False)"]
        items = ", ".join(f"N{k}: v{k}" for k in range(len(self.checked)))
        src += [f"    return {{{items}, 'Crc': data[{n - 1}]}}", ""]
        return "\n".join(src)

    def _bad_frame(self, data: bytes | bytearray) -> FrameError:
        if len(data) != self.length:
            return FrameError(f"{self.name}: {len(data)} data bytes, expected {self.length}")
        return FrameError(f"{self.name}: checksum mismatch")

    def _range_error(self, k: int, v: float, encoding: bool) -> FrameRangeError:
        g = self.checked[k]
        if encoding and not math.isfinite(v):
            return FrameRangeError(f"{self.name}.{g.name}: value {v!r} is not finite")
        return FrameRangeError(f"{self.name}.{g.name}: {v!r} outside [{g.lo:g}, {g.hi:g}]")

    def raw(self, values: dict[str, float]) -> dict[str, int]:
        """The raw integer of every signal but the CRC for physical ``values`` (checked and rounded as
        :meth:`encode`), e.g. to replace one by an out-of-range raw value for :meth:`encode_raw`."""
        w = self.word(values)
        out = {}
        for g in self.checked:
            r = (w >> g.start) & g.mask
            out[g.name] = r - g.mask - 1 if g.signed and r >> (g.length - 1) else r
        return out

    def encode(self, values: dict[str, float]) -> bytes:
        """Payload for physical ``values`` with the CRC filled in; FrameRangeError outside [min, max] / non-finite
        (see :attr:`word`)."""
        return self._finish(self.word(values))

    def encode_raw(self, raw: dict[str, int]) -> bytes:
        """Payload from raw integers *without* range checks (fault injection only; masked to each field)."""
        word = 0
        for g in self.checked:
            word |= (int(raw[g.name]) & g.mask) << g.start
        return self._finish(word)

    def _finish(self, word: int) -> bytes:
        data = word.to_bytes(self.length - 1, "little")
        return data + bytes((self.crc(data),))


def _crc_id(frame_id: int) -> int:
    """The CRC-8 register after the two id bytes (the start of every frame's checksum)."""
    crc = 0xFF
    for b in (frame_id & 0xFF, (frame_id >> 8) & 0xFF):
        crc = _CRC_TABLE[crc ^ b]
    return crc


class FrameCodec:
    """Encode/decode the frames of ``phri.dbc`` with CRC and strict ranges; one instance per bus user.

    ``encode``/``decode``/``encode_raw`` use the :class:`CompiledMessage` of each frame; ``reference_encode`` and
    ``reference_decode`` do the same through cantools (the oracle of the tests, not used per tick)."""

    def __init__(self, path: str | Path = DBC_PATH) -> None:
        self.db = load_dbc(path)
        self.by_id: dict[int, Message] = {m.frame_id: m for m in self.db.messages}
        self.compiled: dict[int, CompiledMessage] = {}
        self._limits: dict[int, tuple[_Limits, ...]] = {}
        for m in self.db.messages:
            if m.signals[-1].name != "Crc" or m.signals[-1].start != 8 * (m.length - 1):
                raise ValueError(f"{path}: {m.name}: the last byte must be the Crc signal")
            self._limits[m.frame_id] = tuple(
                _Limits(s.name, float(s.minimum), float(s.maximum), abs(s.scale) / 2) for s in m.signals[:-1]
            )
            self.compiled[m.frame_id] = CompiledMessage(m)

    def message(self, frame_id: int) -> Message:
        return self.by_id[frame_id]

    def encode(self, frame_id: int, values: dict[str, float]) -> bytes:
        """Frame payload for ``values`` (physical units; ``Crc`` is filled in). Raises FrameRangeError."""
        return self.compiled[frame_id].encode(values)

    def encode_raw(self, frame_id: int, raw: dict[str, int]) -> bytes:
        """Frame payload from raw integers *without* range checks (fault injection only); CRC is valid."""
        return self.compiled[frame_id].encode_raw(raw)

    def decode(self, frame_id: int, data: bytes | bytearray) -> dict[str, float]:
        """Physical values of a received frame; raises FrameError (length, CRC, range) or KeyError (unknown id)."""
        return self.compiled[frame_id].decode(data)

    def reference_encode(self, frame_id: int, values: dict[str, float]) -> bytes:
        """:meth:`encode` through cantools (strict ranges, then the CRC byte): the oracle."""
        msg = self.by_id[frame_id]
        for lim in self._limits[frame_id]:
            v = values[lim.name]
            if not math.isfinite(v):
                raise FrameRangeError(f"{msg.name}.{lim.name}: value {v!r} is not finite")
            if v < lim.lo or v > lim.hi:
                raise FrameRangeError(f"{msg.name}.{lim.name}: {v!r} outside [{lim.lo:g}, {lim.hi:g}]")
        vals = {**values, "Crc": 0}
        try:
            data = bytearray(msg.encode(vals, scaling=True, padding=False, strict=True))
        except cantools.database.EncodeError as exc:
            raise FrameRangeError(f"{msg.name}: {exc}") from exc
        data[-1] = crc8(frame_id, memoryview(data)[:-1])
        return bytes(data)

    def reference_decode(self, frame_id: int, data: bytes | bytearray) -> dict[str, float]:
        """:meth:`decode` through cantools: the oracle."""
        msg = self.by_id[frame_id]
        if len(data) != msg.length:
            raise FrameError(f"{msg.name}: {len(data)} data bytes, expected {msg.length}")
        if crc8(frame_id, memoryview(data)[:-1]) != data[-1]:
            raise FrameError(f"{msg.name}: checksum mismatch")
        values = msg.decode(bytes(data), decode_choices=False, scaling=True)
        for lim in self._limits[frame_id]:
            v = values[lim.name]
            if v < lim.lo - lim.tol or v > lim.hi + lim.tol:
                raise FrameRangeError(f"{msg.name}.{lim.name}: {v!r} outside [{lim.lo:g}, {lim.hi:g}]")
        return values

    def resolution(self, frame_id: int, signal: str) -> float:
        """Quantisation step of a signal in its unit (m, m/s, N)."""
        return abs(self.by_id[frame_id].get_signal_by_name(signal).scale)


def frame_bits_worst(dlc: int, extended: bool = False) -> int:
    """Bits on the wire of one classic CAN data frame with ``dlc`` bytes, worst-case bit stuffing, incl. IFS.

    Stuffed part: SOF, arbitration, control, data, CRC-15 (34 + 8 dlc bits for an 11-bit id, 54 + 8 dlc for
    29-bit); worst case one stuff bit per 4 after the first: floor((n - 1) / 4). Unstuffed tail: CRC delimiter,
    ACK slot + delimiter, 7-bit EOF, 3-bit intermission = 13 bits.
    """
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {dlc}")
    n = (54 if extended else 34) + 8 * dlc
    return n + (n - 1) // 4 + 13


def frame_bits_nominal(dlc: int, extended: bool = False) -> int:
    """Bits of one classic CAN data frame with no stuff bits (the best case), incl. the 3-bit intermission."""
    return (54 if extended else 34) + 8 * dlc + 13


FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def fd_frame_time_us(dlc: int, bitrate: int, data_bitrate: int, worst: bool = True) -> float:
    """Bus time (us) of one CAN FD data frame (11-bit id, bit-rate switch) with ``dlc`` data bytes, incl. IFS.

    ISO 11898-1:2015. At the nominal ``bitrate``: SOF, id, RRS, IDE, FDF, res, BRS (17 bits, worst case 4
    dynamic stuff bits), then ACK slot and delimiter, 7-bit EOF, 3-bit intermission (12). At ``data_bitrate``:
    ESI, DLC and the data (5 + 8 dlc bits; worst case the rest of floor((22 + 8 dlc - 1) / 4) dynamic stuff bits),
    the stuff count (4), CRC-17 (dlc <= 16) or CRC-21 with its fixed stuff bits (6 or 7) and the CRC delimiter.
    ``worst=False``: no dynamic stuff bits (the fixed ones are always there)."""
    if dlc not in FD_LENGTHS:
        raise ValueError(f"CAN FD carries one of {FD_LENGTHS} data bytes, got {dlc}")
    crc, fixed = (17, 6) if dlc <= 16 else (21, 7)
    dyn = (22 + 8 * dlc - 1) // 4 if worst else 0
    arb_stuff = min(dyn, 4)
    nominal = 17 + arb_stuff + 12
    data = 5 + 8 * dlc + (dyn - arb_stuff) + 4 + crc + fixed + 1
    return 1e6 * (nominal / bitrate + data / data_bitrate)


@dataclass(frozen=True)
class FrameLoad:
    """One row of the bus-load table: bus time per frame (us) and the fraction of the bus it takes."""

    name: str
    frame_id: int
    dlc: int
    rate_hz: float
    us_nominal: float  # no stuff bits
    us_worst: float  # worst-case bit stuffing
    load_nominal: float  # fraction of the bus time
    load_worst: float


def bus_load_table(
    period_s: float = 0.001,
    bitrate: int = 1_000_000,
    path: str | Path = DBC_PATH,
    sample_frame: SampleFrame = "classic",
    data_bitrate: int = FD_DATA_BITRATE,
) -> list[FrameLoad]:
    """Bus load per cyclic frame of the DBC at the device period ``period_s`` (s), ``bitrate`` (bit/s) and,
    for CAN FD frames, ``data_bitrate`` (bit/s), for a device sending its sample as ``sample_frame``.

    A frame with ``GenMsgCycleTime`` = 1 ms is sent once per device period; longer cycle times scale with it
    (the heartbeat: every 10 periods). Event frames (fault/state, request) are not counted: they are rare.
    """
    skip = {ID_SAMPLE} if sample_frame == "classic" else set(STATUS_IDS)
    rows = []
    for m in load_dbc(path).messages:
        if not m.cycle_time or m.frame_id in skip:
            continue
        rate = 1.0 / (period_s * m.cycle_time)
        if m.is_fd:
            nom = fd_frame_time_us(m.length, bitrate, data_bitrate, worst=False)
            worst = fd_frame_time_us(m.length, bitrate, data_bitrate)
        else:
            nom, worst = (1e6 * f(m.length) / bitrate for f in (frame_bits_nominal, frame_bits_worst))
        rows.append(FrameLoad(m.name, m.frame_id, m.length, rate, nom, worst, nom * rate * 1e-6, worst * rate * 1e-6))
    return rows


def format_bus_load(
    period_s: float = 0.001,
    bitrate: int = 1_000_000,
    sample_frame: SampleFrame = "classic",
    data_bitrate: int = FD_DATA_BITRATE,
) -> str:
    """The bus-load table as Markdown (as quoted in docs/can-bus.md)."""
    rows = bus_load_table(period_s, bitrate, sample_frame=sample_frame, data_bitrate=data_bitrate)
    form = (
        "classic CAN status frames"
        if sample_frame == "classic"
        else f"the CAN FD sample frame ({data_bitrate / 1e6:g} Mbit/s data phase)"
    )
    out = [
        f"Bus load at {1 / period_s:g} Hz device rate, {bitrate / 1e6:g} Mbit/s, 11-bit ids, sample as {form}:",
        "",
        "| frame | id | DLC | rate (Hz) | us on the bus (no stuffing) | us (worst-case stuffing) | load | load worst |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r.name} | 0x{r.frame_id:03X} | {r.dlc} | {r.rate_hz:g} | {r.us_nominal:.1f} | {r.us_worst:.1f} "
            f"| {100 * r.load_nominal:.1f} % | {100 * r.load_worst:.1f} % |"
        )
    tot_n = sum(r.load_nominal for r in rows)
    tot_w = sum(r.load_worst for r in rows)
    us_per_period = sum(r.us_worst * r.rate_hz * period_s for r in rows)
    out.append(f"| **total** | | | | | | **{100 * tot_n:.1f} %** | **{100 * tot_w:.1f} %** |")
    out.append("")
    out.append(f"Worst case {us_per_period:.1f} us of bus time per {period_s * 1e3:g} ms period.")
    return "\n".join(out)


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def format_frames() -> str:
    """The frame/signal table of the DBC as Markdown."""
    out = [
        "| id | frame | DLC | sender | cycle | signal | bits | scale | range | unit |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in load_dbc().messages:
        cycle = f"{m.cycle_time} ms" if m.cycle_time else "event"
        for i, s in enumerate(m.signals):
            head = (
                f"| 0x{m.frame_id:03X} | {m.name} | {m.length} | {m.senders[0]} | {cycle} " if i == 0 else "| | | | | "
            )
            sign = "signed " if s.is_signed else ""
            out.append(
                f"{head}| {s.name} | {s.start}+{s.length} {sign}| {s.scale:g} | {_num(s.minimum)} .. {_num(s.maximum)} "
                f"| {s.unit or ''} |"
            )
    return "\n".join(out)


def main() -> None:
    print(format_frames())
    for form in SAMPLE_FRAMES:
        print()
        print(format_bus_load(sample_frame=form))


if __name__ == "__main__":
    main()

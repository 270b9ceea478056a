"""Order policies and every other random draw of a session, derived from (protocol seed, participant id).

Derivation (deterministic, documented in docs/protocols.md): a draw for ``stream`` and condition ``cid`` uses
``numpy.random.default_rng(SeedSequence(seed, spawn_key=(STREAMS[stream], *pid_bytes, 0, *cid_bytes)))``
where ``pid_bytes``/``cid_bytes`` are the ASCII bytes of the participant and condition ids (``0`` separates them;
validated ids never contain NUL). Session-wide draws (the order) use ``cid = ""``. So each draw depends only on
the seed, the participant, the stream and the condition: adding a questionnaire does not change the order.

Order policies: ``fixed`` (``order.sequence`` or the listed order), ``random`` (a seeded permutation),
``latin_square`` (Williams design: for n conditions n rows when n is even, 2n when odd; every condition once per
position, every ordered pair of conditions adjacent equally often). Participant number k (``P07`` -> 7) takes
row ``(k - 1) mod rows``, so P01..P04 cover the 4 orders of 4 conditions.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from experiment.protocol.instruments import load_instrument
from experiment.protocol.schema import PulsesProtocol, TargetsProtocol
from experiment.storage.ids import participant_number, validate_participant_id

STREAMS: dict[str, int] = {
    "order": 1,
    "first_target": 2,
    "direction": 3,
    "pulses": 4,  # the seed of the Exp 1 pulse schedule (jitter and direction sequence)
    "questionnaire": 5,  # item order and pole sides of each instrument
    "device": 6,  # the simulated device's sensor noise
    "human": 7,  # the simulated participant (pilot)
}


def seed_sequence(seed: int, participant: str, stream: str, cid: str = "") -> np.random.SeedSequence:
    """The SeedSequence of one draw (see the module docstring)."""
    validate_participant_id(participant)
    key = (STREAMS[stream], *participant.encode("ascii"), 0, *cid.encode("ascii"))
    return np.random.SeedSequence(int(seed), spawn_key=key)


def rng_for(seed: int, participant: str, stream: str, cid: str = "") -> np.random.Generator:
    """A Generator for one draw."""
    return np.random.default_rng(seed_sequence(seed, participant, stream, cid))


def seed_for(seed: int, participant: str, stream: str, cid: str = "") -> int:
    """A 63-bit integer seed for one draw (handed to components that take an int seed)."""
    state = seed_sequence(seed, participant, stream, cid).generate_state(2, dtype=np.uint32)
    return int((int(state[0]) << 31) ^ int(state[1])) & (2**63 - 1)


def williams_square(n: int) -> list[list[int]]:
    """Balanced Latin square (Williams 1949) of condition indices 0..n-1: n rows for even n, 2n for odd n."""
    if n < 1:
        raise ValueError(f"need at least one condition, got {n}")
    first = [0]
    lo, hi = 1, n - 1
    for j in range(1, n):
        if j % 2 == 1:
            first.append(lo)
            lo += 1
        else:
            first.append(hi)
            hi -= 1
    rows = [[(c + r) % n for c in first] for r in range(n)]
    if n % 2 == 1 and n > 1:
        rows += [list(reversed(row)) for row in rows]
    return rows


def latin_square_order(ids: list[str], participant: str) -> list[str]:
    """The Williams row of ``participant`` (number k -> row (k - 1) mod rows) applied to ``ids``."""
    rows = williams_square(len(ids))
    row = rows[(participant_number(participant) - 1) % len(rows)]
    return [ids[i] for i in row]


def draw_order(protocol: PulsesProtocol | TargetsProtocol, participant: str) -> list[str]:
    """The condition order of ``participant`` under the protocol's order policy."""
    ids = [c.id for c in protocol.conditions]
    policy = protocol.order.policy
    if policy == "fixed":
        return list(protocol.order.sequence or ids)
    if policy == "random":
        perm = rng_for(protocol.seed, participant, "order").permutation(len(ids))
        return [ids[i] for i in perm]
    return latin_square_order(ids, participant)


@dataclass
class QuestionnaireDraw:
    """What one administration shows: the item order and, per item, whether the poles are swapped."""

    instrument: str
    item_order: list[str]
    flipped: list[bool]


@dataclass
class ConditionDraw:
    """The draws of one condition, at 1-based ``index`` in the participant's order."""

    index: int
    condition: str
    peak_force_N: float
    task_seed: int
    device_seed: int
    human_seed: int
    first_target: int | None = None  # Exp 2
    direction: str | None = None  # Exp 2: "cw" | "ccw"
    questionnaires: list[QuestionnaireDraw] = field(default_factory=list)

    @property
    def direction_sign(self) -> int:
        """+1 counter-clockwise, -1 clockwise (``experiment.tasks.exp2.TargetTask``'s convention)."""
        return -1 if self.direction == "cw" else 1


@dataclass
class Draws:
    """Every random draw of one participant's session; stored in session.json before the first condition."""

    protocol_seed: int
    participant: str
    policy: str
    order: list[str]
    conditions: list[ConditionDraw]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Draws:
        conds = [
            ConditionDraw(**{**c, "questionnaires": [QuestionnaireDraw(**q) for q in c.get("questionnaires", [])]})
            for c in d["conditions"]
        ]
        return cls(d["protocol_seed"], d["participant"], d["policy"], list(d["order"]), conds)

    def for_condition(self, cid: str) -> ConditionDraw:
        return next(c for c in self.conditions if c.condition == cid)


def _questionnaire_draws(seed: int, participant: str, cid: str, instruments: list[str]) -> list[QuestionnaireDraw]:
    rng = rng_for(seed, participant, "questionnaire", cid)
    out = []
    for qid in instruments:
        inst = load_instrument(qid)
        items = [it.id for it in inst.items]
        # always consume the same number of draws so one flag does not shift the other instruments' draws
        perm = rng.permutation(len(items))
        flips = rng.random(len(items)) < 0.5
        order = [items[i] for i in perm] if inst.randomize.item_order else items
        flipped = [bool(f) for f in flips] if inst.randomize.pole_side else [False] * len(items)
        out.append(QuestionnaireDraw(qid, order, flipped))
    return out


def draw(protocol: PulsesProtocol | TargetsProtocol, participant: str) -> Draws:
    """All draws for ``participant``: order, per condition first target/direction (Exp 2), task, device,
    human and questionnaire seeds."""
    validate_participant_id(participant)
    seed = protocol.seed
    order = draw_order(protocol, participant)
    conds = []
    for pos, cid in enumerate(order, start=1):
        cd = ConditionDraw(
            index=pos,
            condition=cid,
            peak_force_N=protocol.peak_force_N(cid),
            task_seed=seed_for(seed, participant, "pulses", cid),
            device_seed=seed_for(seed, participant, "device", cid) + protocol.device.sim.seed_offset,
            human_seed=seed_for(seed, participant, "human", cid),
            questionnaires=_questionnaire_draws(seed, participant, cid, protocol.questionnaires(cid)),
        )
        if isinstance(protocol, TargetsProtocol):
            t = protocol.targets_for(cid)
            ft = t.first_target
            cd.first_target = (
                int(rng_for(seed, participant, "first_target", cid).integers(t.n_targets)) if ft == "random" else ft
            )
            d = t.direction
            if d == "random":
                d = "cw" if rng_for(seed, participant, "direction", cid).random() < 0.5 else "ccw"
            cd.direction = d
        conds.append(cd)
    return Draws(seed, participant, protocol.order.policy, order, conds)


def task_params(protocol: PulsesProtocol | TargetsProtocol, cd: ConditionDraw) -> dict[str, Any]:
    """Keyword arguments of the condition's task (``experiment.tasks.base.make_task(protocol.task_name, ...)``),
    with the drawn seed (Exp 1) or first target and direction (Exp 2)."""
    if isinstance(protocol, PulsesProtocol):
        return {**protocol.pulses_for(cd.condition).task_params(cd.peak_force_N), "seed": cd.task_seed}
    return protocol.targets_for(cd.condition).task_params(cd.first_target or 0, cd.direction_sign)

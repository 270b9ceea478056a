"""``phri bench power``'s same-run ceiling: what two independent CPU-bound processes gain on this machine."""

from __future__ import annotations

import pytest

from experiment.bench.power import two_process_ceiling


def test_the_two_process_ceiling_is_measured_from_real_processes() -> None:
    """Two ~1 s processes alone and at once: the ceiling is 2 x alone / together, and near the physical bounds
    (two processes cannot do more than twice the work of one on 2 cores, nor need more than twice its time)."""
    # bounds wide enough for this host's drift (one round gave 2.37: alone ran in a slow moment); a measurement
    # outside them is taken again, at most twice: the host's speed drifted while it ran (CI once measured alone
    # 1.39 s, together 0.88 s: 3.17)
    seen = []
    for _ in range(3):
        alone, together, ceiling = two_process_ceiling(repeat=2)
        assert alone > 0.05 and together > 0.05
        assert ceiling == pytest.approx(2.0 * alone / together)
        seen.append((alone, together, ceiling))
        if 0.5 < ceiling < 3.0:
            break
    assert 0.5 < ceiling < 3.0, seen

"""Where the checkout, its shipped protocols and the shared data beside the clone are, for every test.

``needs_shared`` marks a test built on ``../shared`` (the ratings fixture): without it the test skips, named,
instead of aborting collection (nothing here reads a file at import time)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROTOCOLS = ROOT / "protocols"
BAD_INPUTS = ROOT / "tests" / "bad_inputs"  # the bad-input corpus (docs/bad-inputs.md)
SHARED = ROOT.parent / "shared"
FIXTURE_CSV = SHARED / "data" / "exp2_synth_seed101.csv"
EXPECTED_MD = SHARED / "data" / "exp2_synth_seed101_expected.md"
needs_shared = pytest.mark.skipif(not FIXTURE_CSV.exists(), reason=f"{FIXTURE_CSV} absent (../shared beside the clone)")

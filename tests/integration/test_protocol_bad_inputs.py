"""The bad-protocol corpus: every file in tests/bad_inputs must be refused with FILE:LINE: field: message."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from experiment.errors import UserError
from experiment.protocol.loader import load_protocol
from tests.paths import BAD_INPUTS

CORPUS = BAD_INPUTS
EXPECT = re.compile(r"^# expect: line=(\S+) field=(\S+)", re.M)
FILES = sorted(f for f in CORPUS.glob("*.yaml") if f.read_text(encoding="utf-8").startswith("# REJECT"))


def test_corpus_is_large_enough() -> None:
    assert len(FILES) >= 50


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_bad_protocol_is_rejected_with_file_line_field(path: Path) -> None:
    m = EXPECT.search(path.read_text(encoding="utf-8"))
    assert m, f"{path}: no '# expect:' header"
    line, field = m.group(1), m.group(2)
    with pytest.raises(UserError) as exc:
        load_protocol(path)
    msg = str(exc.value)
    assert "\n" not in msg
    prefix = re.escape(str(path)) + (r":\d+: " if line == "any" else f":{line}: ")
    assert re.match(prefix, msg), msg
    assert f": {field}" in msg, msg


def test_cli_check_exits_2_with_one_line() -> None:
    bad = CORPUS / "controller_nc_gt_n.yaml"
    r = subprocess.run(
        [sys.executable, "-m", "experiment.cli", "check", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert f"{bad}:17: controller.mpc.Nc:" in lines[0]

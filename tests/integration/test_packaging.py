"""The wheel: built from a copy of the checkout, installed (``--no-deps``) into a fresh venv, it ships no harness and
``phri check`` finds the shipped protocols and instruments from another directory (experiment.resources).

The fresh venv has no system site-packages; the third-party dependencies (numpy, pydantic, ...) are made visible
through one ``.pth`` line naming the running interpreter's site-packages, which holds no copy of the project (an
editable install there is a finder that a ``.pth`` path does not run), so ``import experiment`` can only be the
wheel's. Building uses pip's build isolation (setuptools >= 77 from pip's cache, or PyPI the first time); without
either the test skips, naming why.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from tests.paths import ROOT

pytestmark = pytest.mark.slow  # every test here takes > ~5 s (or shares a fixture that does)

SKIP = {".git", ".venv", "build", "data", "out", "tests", "__pycache__", ".pytest_cache", ".ruff_cache"}


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(the wheel, the fresh venv's bin folder)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=lambda d, names: [n for n in names if n in SKIP or n.endswith(".egg-info")])
    out = tmp / "dist"
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if r.returncode != 0:
        pytest.skip(f"cannot build the wheel here (no setuptools>=77 in pip's cache, no index?): {r.stderr[-300:]}")
    wheel = next(out.glob("phri_platform-*.whl"))
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(py),
            "install",
            "--no-deps",
            "--no-index",
            "--ignore-installed",
            "-q",
            str(wheel),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if r.returncode != 0 and "no such option: --python" in r.stderr:
        pytest.skip("pip too old for --python")
    assert r.returncode == 0, r.stderr
    # only now the dependencies (--ignore-installed: pip, run from this interpreter, sees its editable install of the
    # project and would otherwise install nothing; it never touches it)
    site = subprocess.check_output([py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], text=True)
    (Path(site.strip()) / "phri_deps.pth").write_text(sysconfig.get_path("purelib") + "\n", encoding="utf-8")
    return wheel, venv / "bin"


def test_wheel_ships_no_harness_and_carries_the_data(installed: tuple[Path, Path]) -> None:
    wheel, _ = installed
    names = zipfile.ZipFile(wheel).namelist()
    assert not [n for n in names if n.startswith(("harness/", "tests/"))]
    assert any(n.startswith("experiment/rt/rig.py") for n in names)
    data = [n.split("/share/phri-platform/", 1)[1] for n in names if "/share/phri-platform/" in n]
    assert "protocols/exp2.yaml" in data and "questionnaires/godspeed_v.yaml" in data


def test_phri_check_of_the_shipped_protocols_from_another_directory(
    installed: tuple[Path, Path], tmp_path: Path
) -> None:
    _, bin_dir = installed
    env = {
        k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PHRI_PROTOCOLS_DIR", "PHRI_QUESTIONNAIRES_DIR")
    }
    where = subprocess.run(
        [bin_dir / "python", "-c", "import experiment, harness"], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert "No module named 'harness'" in where.stderr  # the product imports, the harness is not there
    mod = subprocess.check_output(
        [bin_dir / "python", "-c", "import experiment; print(experiment.__file__)"], cwd=tmp_path, env=env, text=True
    )
    assert str(ROOT) not in mod and str(bin_dir.parent) in mod  # the wheel's copy, not the checkout
    for protocol in ("protocols/exp2.yaml", "exp1.yaml"):
        r = subprocess.run([bin_dir / "phri", "check", protocol], cwd=tmp_path, env=env, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert "valid" in r.stdout
    r = subprocess.run([bin_dir / "phri", "bench", "faults"], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert r.returncode != 0 and "not available" in r.stderr + r.stdout and "Traceback" not in r.stderr

"""CAN configured the python-can way: optional protocol fields, environment and config file, `phri run --can-*`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from experiment.devices.can_device import resolve_bus_config
from experiment.errors import UserError
from experiment.protocol.schema import CanSettings
from tests.paths import ROOT
from tests.phri_cli import exp1_protocol_text

CAN_ENV = ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG")

EXP1 = exp1_protocol_text()
ANSWERS = "format: phri-answers/1\ndefault: {exp1_force_rating: {force: 2}}\n"


@pytest.fixture
def no_can_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """No CAN_* variables and a HOME without can.conf (python-can's default config files are then absent)."""
    for k in CAN_ENV:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    if Path("/etc/can.conf").exists():
        pytest.skip("/etc/can.conf exists on this machine: python-can would read it")
    return tmp_path


def test_protocol_fields_are_optional_and_interface_keywords_pass_through() -> None:
    s = CanSettings.model_validate({})
    assert s.given() == {}
    s = CanSettings.model_validate({"interface": "pcan", "channel": "PCAN_USBBUS1", "bitrate": 500000, "fd": True})
    assert s.given() == {"interface": "pcan", "channel": "PCAN_USBBUS1", "bitrate": 500000, "fd": True}
    with pytest.raises(ValueError, match="bitrate"):
        CanSettings.model_validate({"bitrate": 12345})
    with pytest.raises(ValueError, match="empty"):
        CanSettings.model_validate({"channel": ""})


def test_resolution_order_arguments_then_environment_then_config_file(no_can_env, monkeypatch) -> None:
    with pytest.raises(UserError, match="CAN interface not configured"):
        resolve_bus_config({})
    conf = no_can_env / "lab-can.conf"
    conf.write_text(
        "[default]\ninterface = virtual\nchannel = from-file\nbitrate = 500000\nreceive_own_messages = True\n"
    )
    got = resolve_bus_config({}, conf)
    assert (got["interface"], got["channel"], got["bitrate"]) == ("virtual", "from-file", 500000)
    assert got["receive_own_messages"] is True  # interface-specific keyword from the file
    (no_can_env / ".canrc").write_text("[default]\ninterface = virtual\nchannel = home-canrc\n")
    assert resolve_bus_config({})["channel"] == "home-canrc"  # python-can's own default file
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    monkeypatch.setenv("CAN_BITRATE", "250000")
    got = resolve_bus_config({}, conf)
    assert (got["channel"], got["bitrate"]) == ("from-env", 250000)  # environment before the file
    got = resolve_bus_config({"channel": "given", "fd": False}, conf)
    assert (got["channel"], got["bitrate"], got["fd"]) == ("given", 250000, False)  # arguments first
    with pytest.raises(UserError, match="no such file"):
        resolve_bus_config({}, no_can_env / "missing.conf")
    with pytest.raises(UserError, match="CAN configuration"):
        resolve_bus_config({"interface": "no-such-adapter"})


def _run(tmp_path: Path, env: dict[str, str], *extra: str) -> subprocess.CompletedProcess:
    (tmp_path / "exp1.yaml").write_text(EXP1)
    (tmp_path / "answers.yaml").write_text(ANSWERS)
    argv = [sys.executable, "-m", "experiment", "run", str(tmp_path / "exp1.yaml"), "--participant", "P01"]
    argv += ["--data", str(tmp_path / "data"), "--no-display", "--answers", str(tmp_path / "answers.yaml")]
    return subprocess.run(
        [*argv, "--device", "can", *extra],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=180,
        stdin=subprocess.DEVNULL,
    )


def _env(tmp_path: Path, **kw: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in CAN_ENV and k not in ("DISPLAY", "SDL_VIDEODRIVER")}
    env |= {"HOME": str(tmp_path), "PYTHONPATH": str(ROOT), "PHRI_RT_REALTIME": "0"}
    env["PHRI_SIM_SUPERVISOR"] = json.dumps({"max_overruns": 1_000_000, "max_stall_s": 5.0})
    return env | kw


@pytest.mark.slow
def test_can_interface_from_the_environment_is_used_and_recorded(tmp_path: Path) -> None:
    """`CAN_INTERFACE=virtual phri run ... --device can` runs on python-can's virtual bus (the emulated device in
    the RT process), and session.json records the configuration python-can resolved."""
    r = _run(tmp_path, _env(tmp_path, CAN_INTERFACE="virtual", CAN_CHANNEL="lab-bench"), "--simulate-participant")
    # configuration, not timing: on an overloaded machine the emulated firmware's 50 ms watchdog may end the
    # condition (exit 1, "faulted"); either way the session ran on the bus python-can resolved
    assert r.returncode in (0, 1) and "device backend: can (virtual)" in r.stderr, r.stderr
    meta = json.loads((tmp_path / "data" / "sourcedata" / "sub-P01" / "ses-exp1" / "session.json").read_text())
    dev = meta["extra"]["device"] if "extra" in meta else meta["device"]
    assert dev["backend"] == "can"
    assert dev["device_kw"]["interface"] == "virtual" and dev["device_kw"]["channel"] == "lab-bench"
    att = meta["conditions"][0]["attempts"][0]  # ticked and recorded (how well it keeps 1 kHz is not tested here)
    assert meta["status"] in ("completed", "faulted") and att["timing"]["rows"] == att["timing"]["ticks"] > 0


@pytest.mark.slow
def test_adapter_that_cannot_be_opened_is_one_line_exit_2_and_writes_nothing(tmp_path: Path) -> None:
    r = _run(tmp_path, _env(tmp_path), "--can-interface", "socketcan", "--can-channel", "nosuchcan7")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "'socketcan'" in lines[0] and "'nosuchcan7'" in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "data").exists()
    r = _run(tmp_path, _env(tmp_path))  # nothing configured anywhere
    assert r.returncode == 2 and "CAN interface not configured" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "data").exists()

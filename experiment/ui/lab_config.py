"""Per-machine display settings: the protocol's ``display`` block, then the lab config file, then the command line.

The screen a participant sees depends on the machine (a one-monitor laptop, a two-monitor lab PC), not on the
study, so ``screen``, ``mode`` and ``resolution`` may be set outside the protocol without changing its hash
(a session started with one setting resumes with another). Precedence, highest first:

1. ``phri run --screen N|last --display-mode window|fullscreen --resolution WxH``;
2. the lab config file: ``--lab-config FILE``, else ``$PHRI_LAB_CONFIG``, else ``$XDG_CONFIG_HOME/phri/lab.yaml``
   (``~/.config/phri/lab.yaml``) when it exists::

       format: phri-lab/1
       display: {screen: last, mode: fullscreen, resolution: [1280, 800]}

3. the protocol's ``display`` block (``screen``, ``mode``, ``resolution``).

``screen: last`` is the highest-numbered screen SDL reports: the participant's monitor on a two-monitor lab PC
(screen 0 is the experimenter's), the only monitor on a laptop. The settings used and where each came from are
stored in ``session.json`` (``display_settings``).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

from experiment.errors import UserError

LAB_FORMAT = "phri-lab/1"
KEYS = ("screen", "mode", "resolution")


def default_lab_config_path() -> Path | None:
    """``$PHRI_LAB_CONFIG``, else ``$XDG_CONFIG_HOME/phri/lab.yaml`` if it exists, else None."""
    env = os.environ.get("PHRI_LAB_CONFIG", "").strip()
    if env:
        return Path(env)
    base = Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config")
    p = base / "phri" / "lab.yaml"
    return p if p.is_file() else None


def parse_screen(value: Any, where: str) -> int | str:
    """A screen index (int >= 0) or ``"last"``."""
    if isinstance(value, str) and value.strip().lower() == "last":
        return "last"
    if isinstance(value, bool):
        raise UserError(f"{where}: {value!r} is not a screen index (0, 1, ... or last)")
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise UserError(f"{where}: {value!r} is not a screen index (0, 1, ... or last)") from None
    if n < 0 or str(value).strip() not in (str(n), f"+{n}"):
        raise UserError(f"{where}: {value!r} is not a screen index (0, 1, ... or last)")
    return n


def parse_mode(value: Any, where: str) -> str:
    if value not in ("window", "fullscreen"):
        raise UserError(f"{where}: {value!r} must be window or fullscreen")
    return str(value)


def parse_resolution(value: Any, where: str) -> tuple[int, int]:
    """``"1280x800"`` or ``[1280, 800]`` -> (1280, 800); 320..16384 x 240..16384 px."""
    if isinstance(value, str):
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", value)
        if m is None:
            raise UserError(f"{where}: {value!r} must be WIDTHxHEIGHT, e.g. 1280x800")
        w, h = int(m[1]), int(m[2])
    elif isinstance(value, list | tuple) and len(value) == 2 and all(isinstance(v, int) for v in value):
        w, h = int(value[0]), int(value[1])
    else:
        raise UserError(f"{where}: {value!r} must be [width, height] in px")
    if not (320 <= w <= 16384 and 240 <= h <= 16384):
        raise UserError(f"{where}: {w}x{h} outside 320..16384 x 240..16384 px")
    return (w, h)


def load_lab_config(path: Path) -> dict[str, Any]:
    """The ``display`` settings of a ``phri-lab/1`` file (only the keys it sets)."""
    from experiment.protocol.yamlpos import read_yaml

    _, doc = read_yaml(path, "lab config")
    if not isinstance(doc, dict) or doc.get("format") != LAB_FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else None
        raise UserError(f"{path}: format: must be {LAB_FORMAT!r}, got {got!r}")
    unknown = set(doc) - {"format", "display"}
    if unknown:
        raise UserError(f"{path}: {sorted(unknown)[0]}: unknown key (format, display)")
    disp = doc.get("display") or {}
    if not isinstance(disp, dict):
        raise UserError(f"{path}: display: expected a mapping of {', '.join(KEYS)}")
    bad = set(disp) - set(KEYS)
    if bad:
        raise UserError(f"{path}: display.{sorted(bad)[0]}: unknown key ({', '.join(KEYS)})")
    out: dict[str, Any] = {}
    if "screen" in disp:
        out["screen"] = parse_screen(disp["screen"], f"{path}: display.screen")
    if "mode" in disp:
        out["mode"] = parse_mode(disp["mode"], f"{path}: display.mode")
    if "resolution" in disp:
        out["resolution"] = parse_resolution(disp["resolution"], f"{path}: display.resolution")
    return out


def resolve_display(
    protocol_display: Any, lab_path: Path | None = None, cli: dict[str, Any] | None = None
) -> tuple[dict[str, Any], dict[str, str]]:
    """The effective ``{screen, mode, resolution}`` and, per key, where it came from (protocol | lab config
    path | command line). ``cli`` holds only the options given (already parsed)."""
    eff: dict[str, Any] = {
        "screen": protocol_display.screen,
        "mode": protocol_display.mode,
        "resolution": tuple(protocol_display.resolution),
    }
    src = dict.fromkeys(KEYS, "protocol")
    if lab_path is not None:
        for k, v in load_lab_config(lab_path).items():
            eff[k], src[k] = v, str(lab_path)
    for k, v in (cli or {}).items():
        if v is not None:
            eff[k], src[k] = v, "command line"
    return eff, src

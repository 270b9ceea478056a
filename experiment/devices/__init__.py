"""Device backends behind one interface, chosen by name like python-can's ``can.Bus(interface=...)``.

``open_device("sim" | "can" | "replay", **kw)`` builds the backend and opens it (so it is ready to ``enable()``);
it is also a context manager (``with open_device("sim") as dev: ...`` disables and closes on exit; ``open()`` is
idempotent). Keyword arguments go to the backend:

* ``sim``: :class:`experiment.devices.sim.SimDevice` (``human=None, seed=0, spec=None``, physics/noise options);
* ``can``: :class:`experiment.devices.can_device.CanDevice` (python-can configuration: ``interface``, ``channel``,
  ``bitrate`` from the arguments, the environment or python-can's config file);
* ``replay``: :class:`experiment.devices.replay.ReplayDevice` (``trace`` path or DataFrame, ``positions=False``).
"""

from __future__ import annotations

import importlib
from typing import Any

from experiment.devices.base import Device, DeviceSpec, Sample, Status
from experiment.errors import UserError

BACKENDS: dict[str, tuple[str, str]] = {
    "sim": ("experiment.devices.sim", "SimDevice"),
    "can": ("experiment.devices.can_device", "CanDevice"),
    "replay": ("experiment.devices.replay", "ReplayDevice"),
}

__all__ = ["BACKENDS", "Device", "DeviceSpec", "Sample", "Status", "open_device", "device_class"]


def device_class(kind: str) -> type[Device]:
    """The backend class registered under ``kind``; an unknown name is a UserError listing the choices."""
    if kind not in BACKENDS:
        raise UserError(f"device: unknown backend {kind!r} (choose one of: {', '.join(BACKENDS)})")
    module_name, cls_name = BACKENDS[kind]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == module_name:
            raise UserError(f"device: backend {kind!r} is not available in this installation ({exc})") from exc
        raise
    return getattr(module, cls_name)


def open_device(kind: str = "sim", **kw: Any) -> Device:
    """Build and open the ``kind`` backend with ``kw``; see the module docstring."""
    dev = device_class(kind)(**kw)
    dev.open()
    return dev

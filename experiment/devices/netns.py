"""A private network namespace with only loopback, for the emulated device's ``udp_multicast`` bus.

python-can's ``udp_multicast`` interface is the bus that crosses processes without hardware: every bus on the
same group and port sees every frame. Multicast must never leave the machine, so the emulated device and the RT
process talk only inside a network namespace of their own whose one interface is ``lo`` (brought up, with the
multicast route ``224.0.0.0/4 dev lo`` the kernel needs to join a group). Nothing in it can reach a network.

* :func:`enter_private_netns` moves the calling thread (the RT process's main thread: every process and socket
  it creates afterwards follows) into a new namespace -- root or ``CAP_SYS_ADMIN`` -- or, if the process already
  runs in a loopback-only namespace (``unshare -rn phri ...`` for a user without root), uses that one.
  Otherwise it raises :class:`NetnsUnavailable` with the one-line way out.
* :func:`private_netns` does the same for a block and returns the calling thread to its namespace afterwards
  (``setns``); sockets and processes created inside stay in the private one (the fault matrix's real-time rows,
  tests).

Linux only; ``ip`` (iproute2) configures ``lo``.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import shutil
import socket
import subprocess
from collections.abc import Iterator

from experiment.errors import UserError

CLONE_NEWNET = 0x40000000
MULTICAST_ROUTE = "224.0.0.0/4"
HOW = (
    "run it inside a private network namespace with only loopback: as root `unshare -n phri ...`, "
    "without root `unshare -rn phri ...` (the platform brings lo up itself)"
)


class NetnsUnavailable(UserError):
    """No private loopback-only network namespace could be had (no privilege, no ``ip``, not Linux)."""


def interfaces() -> list[str]:
    """Names of the network interfaces of the calling thread's namespace."""
    return [name for _, name in socket.if_nameindex()]


def loopback_only() -> bool:
    """True if the calling thread's network namespace has no interface but ``lo``."""
    try:
        return interfaces() == ["lo"]
    except OSError:
        return False


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def _ip(*args: str) -> subprocess.CompletedProcess:
    ip = shutil.which("ip") or next((p for p in ("/usr/sbin/ip", "/sbin/ip") if os.path.exists(p)), None)
    if ip is None:
        raise NetnsUnavailable("`ip` (iproute2) not found: it brings up lo in the emulated bus's namespace")
    return subprocess.run([ip, *args], capture_output=True, text=True, check=False)


def setup_loopback() -> None:
    """Bring ``lo`` up and add the multicast route over it (idempotent); only inside a loopback-only namespace."""
    if not loopback_only():
        raise NetnsUnavailable(f"refusing to configure a namespace with interfaces {interfaces()}: {HOW}")
    up = _ip("link", "set", "lo", "up")
    if up.returncode != 0:
        raise NetnsUnavailable(f"cannot bring lo up ({up.stderr.strip()}): {HOW}")
    route = _ip("route", "replace", MULTICAST_ROUTE, "dev", "lo")
    if route.returncode != 0:
        raise NetnsUnavailable(f"cannot add the multicast route on lo ({route.stderr.strip()}): {HOW}")


def _unshare() -> None:
    if not hasattr(os, "sched_setaffinity"):  # not Linux
        raise NetnsUnavailable(f"the emulated CAN bus needs Linux network namespaces: {HOW}")
    if _libc().unshare(CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise NetnsUnavailable(f"cannot create a network namespace ({os.strerror(err)}): {HOW}")


def enter_private_netns() -> str:
    """Put the calling thread in a loopback-only network namespace, configured; returns what was done.

    Already in one (``unshare -rn``): configure it. Else ``unshare(CLONE_NEWNET)`` (needs root/CAP_SYS_ADMIN).
    Raises :class:`NetnsUnavailable` (a :class:`~experiment.errors.UserError`: one line) when neither works.
    """
    if loopback_only():
        setup_loopback()
        return "emulated bus: in the loopback-only network namespace given"
    _unshare()
    setup_loopback()
    return "emulated bus: private network namespace (lo only)"


@contextlib.contextmanager
def private_netns() -> Iterator[str]:
    """:func:`enter_private_netns` for a block; the calling thread returns to its own namespace after it."""
    if loopback_only():
        setup_loopback()
        yield "emulated bus: in the loopback-only network namespace given"
        return
    fd = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
    try:
        _unshare()
        try:
            setup_loopback()
            yield "emulated bus: private network namespace (lo only)"
        finally:
            if _libc().setns(fd, CLONE_NEWNET) != 0:
                raise OSError(ctypes.get_errno(), "setns back to the original network namespace failed")
    finally:
        os.close(fd)


def available() -> str | None:
    """None if :func:`private_netns` can work here, else the reason (tests skip with it)."""
    try:
        with private_netns():
            return None
    except (UserError, OSError) as exc:
        return str(exc)

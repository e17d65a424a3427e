"""Filesystem, network and signal confinement of the current process with Linux Landlock.

Landlock (Linux 5.13 and newer) lets an unprivileged process give up access
for itself and all its future children, for good: after :func:`restrict`,
the process can open only files below the folders it allowed, cannot make or
accept TCP connections (ABI 4 and newer), and cannot signal processes
outside its own confinement (ABI 6 and newer). The grader confines the
process that runs a student's code this way before the first cell runs.

Standard library only (``ctypes`` system calls), so the process running
student code needs nothing of the kit to use it.
"""

from __future__ import annotations

import ctypes
import os
import platform
import struct

__all__ = ["abi_version", "restrict", "LandlockUnavailable"]

# x86_64 and aarch64 share these numbers (they were added after the tables were unified).
_SYS_CREATE_RULESET, _SYS_ADD_RULE, _SYS_RESTRICT_SELF = 444, 445, 446
_CREATE_RULESET_VERSION = 1
_RULE_PATH_BENEATH = 1
_PR_SET_NO_NEW_PRIVS = 38

_EXECUTE, _WRITE_FILE, _READ_FILE, _READ_DIR = 1 << 0, 1 << 1, 1 << 2, 1 << 3
_REMOVE_DIR, _REMOVE_FILE, _MAKE_CHAR, _MAKE_DIR, _MAKE_REG = 1 << 4, 1 << 5, 1 << 6, 1 << 7, 1 << 8
_MAKE_SOCK, _MAKE_FIFO, _MAKE_BLOCK, _MAKE_SYM = 1 << 9, 1 << 10, 1 << 11, 1 << 12
_REFER, _TRUNCATE, _IOCTL_DEV = 1 << 13, 1 << 14, 1 << 15
_NET_BIND_TCP, _NET_CONNECT_TCP = 1 << 0, 1 << 1
_SCOPE_ABSTRACT_UNIX_SOCKET, _SCOPE_SIGNAL = 1 << 0, 1 << 1

_READ = _EXECUTE | _READ_FILE | _READ_DIR
_FILE_ONLY = _EXECUTE | _WRITE_FILE | _READ_FILE | _TRUNCATE | _IOCTL_DEV


class LandlockUnavailable(OSError):
    """This system cannot confine a process with Landlock (not Linux, an old kernel, or Landlock disabled)."""


def _libc():
    return ctypes.CDLL(None, use_errno=True)


def abi_version() -> int:
    """The kernel's Landlock ABI version; 0 when Landlock cannot be used here."""
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "aarch64", "AMD64", "arm64"):
        return 0
    libc = _libc()
    libc.syscall.restype = ctypes.c_long
    v = libc.syscall(_SYS_CREATE_RULESET, None, ctypes.c_size_t(0), ctypes.c_uint32(_CREATE_RULESET_VERSION))
    return int(v) if v > 0 else 0


def _fs_rights(abi: int) -> int:
    rights = (1 << 13) - 1  # ABI 1: execute .. make_sym
    if abi >= 2:
        rights |= _REFER
    if abi >= 3:
        rights |= _TRUNCATE
    if abi >= 5:
        rights |= _IOCTL_DEV
    return rights


def restrict(read: list[str], write: list[str]) -> dict[str, bool]:
    """Confine this process (and its future children) for good.

    Parameters
    ----------
    read : list of str
        Files and folders (with everything below them) that may be read and
        executed. Paths that do not exist are skipped.
    write : list of str
        Files and folders that may also be written, created and removed.

    Returns
    -------
    dict
        What is enforced: ``{"filesystem": True, "tcp": bool, "signals": bool}`` (``tcp``: no TCP
        connect or bind, ABI 4+; ``signals``: no signal to, and no abstract UNIX socket of, a
        process outside this confinement, ABI 6+).

    Raises
    ------
    LandlockUnavailable
        When the kernel does not support Landlock; nothing is restricted then.
    """
    abi = abi_version()
    if abi < 1:
        raise LandlockUnavailable("Landlock is not available on this system (Linux 5.13+ with Landlock enabled is needed)")
    libc = _libc()
    libc.syscall.restype = ctypes.c_long
    fs = _fs_rights(abi)
    net = (_NET_BIND_TCP | _NET_CONNECT_TCP) if abi >= 4 else 0
    scoped = (_SCOPE_ABSTRACT_UNIX_SOCKET | _SCOPE_SIGNAL) if abi >= 6 else 0
    if abi >= 6:
        attr = struct.pack("<QQQ", fs, net, scoped)
    elif abi >= 4:
        attr = struct.pack("<QQ", fs, net)
    else:
        attr = struct.pack("<Q", fs)
    buf = ctypes.create_string_buffer(attr, len(attr))
    ruleset = libc.syscall(_SYS_CREATE_RULESET, buf, ctypes.c_size_t(len(attr)), ctypes.c_uint32(0))
    if ruleset < 0:
        raise LandlockUnavailable(f"landlock_create_ruleset failed: {os.strerror(ctypes.get_errno())}")
    try:
        for paths, rights in ((read, _READ), (write, fs)):
            for p in paths:
                try:
                    fd = os.open(p, os.O_PATH | os.O_CLOEXEC)
                except OSError:
                    continue
                try:
                    allowed = rights if os.path.isdir(p) else rights & _FILE_ONLY
                    rule = ctypes.create_string_buffer(struct.pack("<Qi", allowed & fs, fd), 12)
                    if libc.syscall(_SYS_ADD_RULE, ctypes.c_int(ruleset), ctypes.c_int(_RULE_PATH_BENEATH), rule, ctypes.c_uint32(0)) < 0:
                        raise OSError(ctypes.get_errno(), f"landlock_add_rule({p}) failed: {os.strerror(ctypes.get_errno())}")
                finally:
                    os.close(fd)
        if libc.prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS) failed")
        if libc.syscall(_SYS_RESTRICT_SELF, ctypes.c_int(ruleset), ctypes.c_uint32(0)) < 0:
            raise OSError(ctypes.get_errno(), f"landlock_restrict_self failed: {os.strerror(ctypes.get_errno())}")
    finally:
        os.close(ruleset)
    return {"filesystem": True, "tcp": bool(net), "signals": bool(scoped)}

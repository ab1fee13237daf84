"""An agent hides its credentials folder from itself once it has read its own secret.

Every process of a run is the same OS user, so file modes cannot keep agent 3 from reading
the ground station's password in the same folder. Linux's Landlock (an unprivileged
sandbox, kernel 5.13 and later) can: after reading its own file, a process gives up all
access to the folder, for itself and every process it starts. It keeps everything else:
each entry beside the folder and beside each of its ancestors is allowed in full, so the
program's files, /usr, /proc, /tmp and the run's logs are as before; only the folder's
hierarchy is gone (opening a file in it fails with EACCES). Symbolic links beside those
ancestors are not followed (their targets are allowed where they really are). The
ancestors themselves can no longer be listed or written (Landlock's rules are
hierarchies: a right on a folder is a right on all beneath it), so a process that makes
files next to its credentials folder (the world's flight record in the run folder) does
not use this; an agent makes no files.

Where Landlock is missing (another kernel, another OS) nothing changes and
:func:`hide` says so. The syscalls are made with ctypes (``<linux/landlock.h>``).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import platform
import struct
import sys
from pathlib import Path

__all__ = ["hide"]

_CREATE, _ADD, _RESTRICT = 444, 445, 446  # syscall numbers (the same on x86-64 and arm64)
_VERSION = 1  # landlock_create_ruleset flag: ask for the ABI version
_PATH_BENEATH = 1
_NO_NEW_PRIVS = 38  # prctl
# access rights by the ABI version that brought them; the first group applies to files
_FILE = {1: 0b111, 3: 1 << 14, 5: 1 << 15}  # execute, write, read; truncate; ioctl
_DIR = {1: 0b1_1111_1111_1000, 2: 1 << 13}  # read_dir .. make_sym; refer


def _rights(abi: int, table: dict[int, int]) -> int:
    return sum(bits for version, bits in table.items() if abi >= version)


def _libc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux") or platform.machine() not in ("x86_64",
                                                                           "aarch64"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None


def _open_path(path: str) -> int | None:
    try:
        return os.open(path, os.O_PATH | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return None


def _beside(folder: Path) -> list[tuple[Path, bool]]:
    """Every entry beside ``folder`` and beside each of its ancestors (not symbolic
    links), with whether it is a directory."""
    out = []
    for parent, child in zip(folder.parents, [folder, *folder.parents], strict=False):
        with contextlib.suppress(OSError), os.scandir(parent) as it:
            for e in it:
                if e.name != child.name and not e.is_symlink():
                    out.append((Path(e.path), e.is_dir(follow_symlinks=False)))
    return out


def hide(folder: str | Path) -> str:
    """Give up every access to ``folder`` (and what is in it) for this process and its
    children, keeping the rest of the file system; returns a line saying what was done
    (or why not). Call it after the secrets it holds have been read."""
    folder = Path(os.path.realpath(folder))
    here = Path(os.path.realpath(sys.prefix))
    if folder == Path("/") or here == folder or folder in here.parents:
        return f"{folder} not hidden: it holds this program's files"
    libc = _libc()
    if libc is None:
        return f"{folder} not hidden: no Landlock on this platform"
    abi = libc.syscall(_CREATE, None, ctypes.c_size_t(0), ctypes.c_uint32(_VERSION))
    if abi < 1:
        return f"{folder} not hidden: Landlock is not enabled in this kernel"
    files, dirs = _rights(abi, _FILE), _rights(abi, _FILE) | _rights(abi, _DIR)
    attr = ctypes.create_string_buffer(struct.pack("=Q", dirs))
    ruleset = libc.syscall(_CREATE, attr, ctypes.c_size_t(8), ctypes.c_uint32(0))
    if ruleset < 0:
        return f"{folder} not hidden: landlock_create_ruleset: {os.strerror(ctypes.get_errno())}"
    try:
        for path, is_dir in _beside(folder):
            fd = _open_path(str(path))
            if fd is None:
                continue
            try:
                rule = ctypes.create_string_buffer(struct.pack("=Qi", dirs if is_dir else files,
                                                               fd))
                libc.syscall(_ADD, ruleset, ctypes.c_int(_PATH_BENEATH), rule,
                             ctypes.c_uint32(0))
            finally:
                os.close(fd)
        if libc.prctl(_NO_NEW_PRIVS, 1, 0, 0, 0) != 0 or libc.syscall(
                _RESTRICT, ruleset, ctypes.c_uint32(0)) != 0:
            return f"{folder} not hidden: {os.strerror(ctypes.get_errno())}"
    finally:
        os.close(ruleset)
    return f"{folder} hidden from this process (Landlock ABI {abi})"

"""Files the package writes and reads: atomic writes, and ``.npz`` archives read safely.

Every file the package writes goes through :func:`atomic_write`: readers see the old file
or the new one, never half of one, and the file gets the permissions of an ordinary
``open(path, "w")`` (``0o666`` less the user's umask). The data go first to a hidden
temporary file beside the target, ``.<name>.<pid>.<random>.tmp``; those left by writers
that were killed (SIGKILL, power loss) are removed by a process's first write into that
folder, e.g. the re-run of the killed command (:func:`remove_stale_temporaries`). Every
``.npz`` it reads goes
through :func:`read_npz`, which turns a truncated, corrupt or oversized archive into a
:class:`ValueError` that names the file, before any array is allocated.
"""

from __future__ import annotations

import errno
import math
import os
import re
import tempfile
import time
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "MAX_NPZ_BYTES",
    "atomic_savefig",
    "atomic_write",
    "check_writable_file",
    "check_writable_folder",
    "read_npz",
    "remove_stale_temporaries",
    "umask",
]

#: Largest total size of the arrays of an ``.npz`` that :func:`read_npz` loads, bytes.
MAX_NPZ_BYTES = 2**31
#: A temporary file that names no process (an earlier version's) is stale once older than
#: this, s.
STALE_TEMPORARY_AGE_S = 60.0
#: A temporary file that names a running process is stale once older than this, s: no
#: write takes a day, and the process id may have been reused since its writer died.
LIVE_TEMPORARY_AGE_S = 86400.0
#: The temporary files of :func:`atomic_write`: ``.<name>.<pid>.<random>.tmp``, and an
#: earlier version's ``.<name>.<random>.tmp`` (``random``: :func:`tempfile.mkstemp`'s 8
#: characters).
_TEMPORARY = re.compile(r"\.(?P<name>.+?)(?:\.(?P<pid>\d+))?\.[a-z0-9_]{8}\.tmp")
#: Folders this process has written into, so cleaned of stale temporary files already
#: (once per folder: listing a folder of many files at every write would cost more than
#: the write).
_CLEANED: set[str] = set()


def umask() -> int:
    """The process's file-creation mask (read without changing it for good)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike[str], write: Callable[[BinaryIO], object]) -> None:
    """Write ``path`` with ``write(handle)`` (a binary file), never leaving it half-written.

    The data go to a temporary file ``.<name>.<pid>.<random>.tmp`` in the same folder,
    flushed to disk, which then replaces ``path`` (:func:`os.replace`); readers see the
    old file or the new one. The folder is created if needed; at this process's first
    write into it, stale temporary files there (killed writers') are removed
    (:func:`remove_stale_temporaries`). On any error (Ctrl-C included) the
    temporary file is removed and an existing file at ``path`` is left as it was. The file
    is created with mode ``0o666 & ~umask``, as ``open`` would. A symbolic link at
    ``path`` is kept: its target is written.

    Raises:
        IsADirectoryError: if ``path`` is a folder.
        ValueError: if ``path`` is an existing device, pipe or socket (``/dev/null`` is
            never replaced by a file).
        OSError: from the file system (the folder is not writable, the disk is full...),
            naming ``path`` (never the temporary file) when it names no other file.
    """
    path = Path(path)
    if path.is_symlink():
        path = Path(os.path.realpath(path))
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
    _check_replaceable(path, "cannot write")
    path.parent.mkdir(parents=True, exist_ok=True)
    folder = os.path.realpath(path.parent)
    if folder not in _CLEANED:
        remove_stale_temporaries(folder)
        _CLEANED.add(folder)
    prefix = f".{path.name}.{os.getpid()}."
    tmp: str | None = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=prefix, suffix=".tmp")
        os.fchmod(fd, 0o666 & ~umask())
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except OSError as err:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        named = None if err.filename is None else os.fsdecode(err.filename)
        ours = named is None or Path(named).name.startswith(prefix)  # the temporary file
        if ours and err.errno is not None:  # e.g. a full disk: name the user's file
            raise OSError(err.errno, err.strerror, str(path)) from err
        raise
    except BaseException:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        raise


def _process_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (``True`` where that cannot be told)."""
    if os.name != "posix":
        return True  # os.kill(pid, 0) would end the process on Windows
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return pid < 2**31  # another user's process; an impossible id is no process
    return True


def remove_stale_temporaries(
    folder: str | os.PathLike[str], age_s: float = STALE_TEMPORARY_AGE_S
) -> int:
    """Remove the temporary files :func:`atomic_write` left in ``folder`` when their
    writer is gone; their count.

    A temporary file ``.<name>.<pid>.<random>.tmp`` is stale if process ``pid`` is not
    running on this machine, or if it is older than :data:`LIVE_TEMPORARY_AGE_S` (the id
    reused since); one that names no process (an earlier version's
    ``.<name>.<random>.tmp``) if it is older than ``age_s`` seconds and its file ``name``
    exists beside it. Any other file is kept, a write under way or not one of these.
    Files that cannot be removed are left.
    """
    try:
        with os.scandir(folder) as scan:
            entries = [e for e in scan if e.name[:1] == "." and e.name.endswith(".tmp")]
    except OSError:
        return 0
    now, removed = time.time(), 0
    for entry in entries:
        match = _TEMPORARY.fullmatch(entry.name)
        if match is None:
            continue
        try:
            age = now - entry.stat(follow_symlinks=False).st_mtime
            if match["pid"] is None:
                target = os.path.join(os.path.dirname(entry.path), match["name"])
                stale = age > age_s and os.path.lexists(target)
            else:
                pid = int(match["pid"])
                stale = age > LIVE_TEMPORARY_AGE_S or not _process_alive(pid)
            if stale and entry.is_file(follow_symlinks=False):
                os.unlink(entry.path)
                removed += 1
        except OSError:
            continue
    return removed


def atomic_savefig(
    fig: Any, path: str | os.PathLike[str], dpi: float = 120, **savefig_kwargs: Any
) -> None:
    """Save the matplotlib figure ``fig`` to ``path`` through :func:`atomic_write`.

    The format is the suffix of ``path`` (``.png``, ``.pdf``, ``.svg``...): matplotlib
    writes to the temporary file's handle, so a failure while drawing or writing leaves
    an existing file at ``path`` intact, and the file gets the user's umask.
    """
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if not fmt:
        raise ValueError(f"cannot draw to {str(path)!r}: give a file name with a suffix (.png)")
    atomic_write(path, lambda handle: fig.savefig(handle, format=fmt, dpi=dpi, **savefig_kwargs))


def _check_replaceable(path: Path, label: str) -> None:
    """ValueError if ``path`` exists and is a folder or not a regular file."""
    if path.is_dir():
        raise ValueError(f"{label} {str(path)!r} is a folder; give a file path")
    if path.exists() and not path.is_file():
        raise ValueError(
            f"{label} {str(path)!r} is not a regular file (a device, pipe or socket); "
            "give a file path"
        )


def _check_parent_folder(path: Path, label: str) -> None:
    """ValueError unless the nearest existing ancestor of ``path`` is a writable folder."""
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{label} {str(path)!r}: {str(parent)!r} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{label} {str(path)!r}: the folder {str(parent)!r} is not writable")


def check_writable_file(path: str | os.PathLike[str], label: str) -> Path:
    """``path`` as a :class:`Path` if a file can be written there; ValueError otherwise.

    Checked before any long work, so that a bad output path fails at once: ``path`` must
    not be a folder (nor a device, pipe or socket), and its nearest existing parent must
    be a writable folder (missing folders are created on writing). ``label`` (e.g.
    ``"--json"``) starts the message.
    """
    path = Path(path)
    if path.is_symlink():
        path = Path(os.path.realpath(path))
    _check_replaceable(path, label)
    _check_parent_folder(path, label)
    return path


def check_writable_folder(path: str | os.PathLike[str], label: str) -> Path:
    """``path`` as a :class:`Path` if files can be written into it; ValueError otherwise.

    The sibling of :func:`check_writable_file` for output folders: ``path`` must be a
    writable folder, or not exist yet with a writable folder as its nearest existing
    ancestor (it is created on writing), never a file.
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise ValueError(f"{label} {str(path)!r} is a file; give a folder")
        if not os.access(path, os.W_OK | os.X_OK):
            raise ValueError(f"{label} {str(path)!r}: the folder is not writable")
        return path
    _check_parent_folder(path, label)
    return path


def _header(handle: BinaryIO, name: str) -> tuple[tuple[int, ...], bool, np.dtype]:
    """``(shape, fortran_order, dtype)`` of the ``.npy`` member ``name`` at ``handle``."""
    version = np.lib.format.read_magic(handle)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(handle)
    else:
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(handle)
    if dtype.hasobject:
        raise ValueError(f"array {name!r} holds Python objects")
    return shape, fortran, dtype


def read_npz(
    path: str | os.PathLike[str], required: tuple[str, ...] = (), max_bytes: int = MAX_NPZ_BYTES
) -> dict[str, NDArray]:
    """All arrays of the ``.npz`` at ``path``, as a dict; ValueError naming the file on any
    problem.

    Raises:
        FileNotFoundError: if there is no file at ``path``.
        ValueError: a folder, not a zip archive (a ``.npy`` included), truncated or corrupt
            data, object arrays, a missing ``required`` array, or arrays whose headers
            declare more than ``max_bytes`` in all (checked before allocating them).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no file {str(path)!r}")
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, not an .npz archive")
    arrays: dict[str, NDArray] = {}
    try:
        with zipfile.ZipFile(path) as archive:
            names = [n for n in archive.namelist() if n.endswith(".npy")]
            headers = {}
            for name in names:  # every header first: nothing is allocated past the limit
                with archive.open(name) as handle:
                    headers[name] = _header(handle, name)
            declared = sum(  # Python ints: no wrap-around
                math.prod(int(n) for n in shape) * dtype.itemsize
                for shape, _, dtype in headers.values()
            )
            if declared > max_bytes:
                raise ValueError(
                    f"its arrays declare {declared} bytes, over the limit of {max_bytes}"
                )
            for name in names:
                shape, fortran, dtype = headers[name]
                with archive.open(name) as handle:
                    _header(handle, name)
                    count = math.prod(int(n) for n in shape)
                    data = handle.read(count * dtype.itemsize)
                if len(data) != count * dtype.itemsize:
                    raise ValueError(f"array {name!r} is truncated")
                array = np.frombuffer(data, dtype=dtype, count=count).copy()
                order = "F" if fortran else "C"
                arrays[name[: -len(".npy")]] = array.reshape(shape, order=order)
    except (zipfile.BadZipFile, zlib.error, NotImplementedError, RuntimeError):
        # a corrupt directory or data: zipfile's own errors (a bad compression method or
        # version, a flipped 'encrypted' flag, a broken deflate stream)
        raise ValueError(f"{path}: not an .npz archive (or a truncated one)") from None
    except (ValueError, OSError, EOFError, KeyError, SyntaxError) as err:
        raise ValueError(f"{path}: malformed .npz archive ({err})") from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise ValueError(f"{path}: missing arrays {missing}")
    return arrays

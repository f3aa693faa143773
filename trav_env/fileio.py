"""Files the package writes and reads: atomic writes, and ``.npz`` archives read safely.

Every file the package writes goes through :func:`atomic_write`: readers see the old file
or the new one, never half of one, and the file gets the permissions of an ordinary
``open(path, "w")`` (``0o666`` less the user's umask). Every ``.npz`` it reads goes
through :func:`read_npz`, which turns a truncated, corrupt or oversized archive into a
:class:`ValueError` that names the file, before any array is allocated.
"""

from __future__ import annotations

import os
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import NDArray

__all__ = ["MAX_NPZ_BYTES", "atomic_write", "check_writable_file", "read_npz", "umask"]

#: Largest total size of the arrays of an ``.npz`` that :func:`read_npz` loads, bytes.
MAX_NPZ_BYTES = 2**31


def umask() -> int:
    """The process's file-creation mask (read without changing it for good)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike[str], write: Callable[[BinaryIO], object]) -> None:
    """Write ``path`` with ``write(handle)`` (a binary file), never leaving it half-written.

    The data go to a temporary file in the same folder, flushed to disk, which then
    replaces ``path`` (:func:`os.replace`); readers see the old file or the new one. The
    folder is created if needed; on any error (Ctrl-C included) the temporary file is
    removed. The file is created with mode ``0o666 & ~umask``, as ``open`` would.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~umask())
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_writable_file(path: str | os.PathLike[str], label: str) -> Path:
    """``path`` as a :class:`Path` if a file can be written there; ValueError otherwise.

    Checked before any long work, so that a bad output path fails at once: ``path`` must
    not be a folder, and its nearest existing parent must be a writable folder (missing
    folders are created on writing).
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{label} {str(path)!r} is a folder; give a file path")
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{label} {str(path)!r}: {str(parent)!r} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{label} {str(path)!r}: the folder {str(parent)!r} is not writable")
    return path


def _member_bytes(archive: zipfile.ZipFile, name: str) -> int:
    """Bytes the ``.npy`` member ``name`` declares in its header (shape times item size)."""
    with archive.open(name) as handle:
        version = np.lib.format.read_magic(handle)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(handle)
        else:
            shape, _, dtype = np.lib.format.read_array_header_2_0(handle)
    if dtype.hasobject:
        raise ValueError(f"array {name!r} holds Python objects")
    return int(np.prod(shape, dtype=np.int64)) * dtype.itemsize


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
    try:
        with zipfile.ZipFile(path) as archive:
            names = [n for n in archive.namelist() if n.endswith(".npy")]
            declared = sum(_member_bytes(archive, n) for n in names)
            if declared > max_bytes:
                raise ValueError(
                    f"its arrays declare {declared} bytes, over the limit of {max_bytes}"
                )
        arrays: dict[str, NDArray] = {}
        with np.load(path, allow_pickle=False) as data:
            for name in data.files:
                arrays[name] = np.array(data[name])
    except zipfile.BadZipFile:
        raise ValueError(f"{path}: not an .npz archive (or a truncated one)") from None
    except (ValueError, OSError, EOFError, KeyError, SyntaxError) as err:
        raise ValueError(f"{path}: malformed .npz archive ({err})") from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise ValueError(f"{path}: missing arrays {missing}")
    return arrays

"""``TraversabilityMap.load`` on bad archives: truncated, corrupt, an .npy for an .npz, a
header that declares a huge array; each error names the file."""

from __future__ import annotations

import shutil
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

import trav_env  # noqa: F401  (registers the environments)
from trav_env.maps import TraversabilityMap

from support import SMALL

# -- TraversabilityMap.load -------------------------------------------------------------------


@pytest.fixture(scope="module")
def map_bytes(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("map") / "good.npz"
    TraversabilityMap.perlin(octaves=3, seed=8, h=0.25, bounds=SMALL)[0].save(path)
    return path.read_bytes()


def _load_error(path: Path) -> str:
    with pytest.raises(ValueError) as info:
        TraversabilityMap.load(path)
    assert path.name in str(info.value)
    return str(info.value)


def test_load_truncated_archives_name_the_file(tmp_path, map_bytes):
    """ "`TraversabilityMap.load`: truncated ... archives ...: a ValueError naming
    the file." """
    for cut in sorted({0, 1, 30, 100, *range(0, len(map_bytes), len(map_bytes) // 9)[1:]}):
        path = tmp_path / f"cut{cut}.npz"
        path.write_bytes(map_bytes[:cut])
        _load_error(path)
    path = tmp_path / "last.npz"
    path.write_bytes(map_bytes[:-1])
    _load_error(path)


def test_load_corrupt_archives_name_the_file(tmp_path, map_bytes):
    """ "`TraversabilityMap.load`: ... corrupt archives ...: a ValueError naming the
    file." (every byte of the zip directory, and the data of a stored and a deflated archive:
    zipfile's own NotImplementedError, RuntimeError and zlib.error included)"""
    path = tmp_path / "corrupt.npz"

    def flipped(data: bytes, at: int, mask: int) -> Path:
        changed = bytearray(data)
        changed[at] ^= mask
        path.write_bytes(bytes(changed))
        return path

    for at in range(map_bytes.index(b"PK\x01\x02"), len(map_bytes)):  # directory, end record
        for mask in (0xFF, 0x01):
            try:
                TraversabilityMap.load(flipped(map_bytes, at, mask))
            except ValueError as err:  # some bytes (a date, a comment length) do no harm
                assert path.name in str(err), (at, mask, err)
    data_of_t = map_bytes.index(b"\x93NUMPY", map_bytes.index(b"T.npy")) + 200  # T's values
    _load_error(flipped(map_bytes, data_of_t, 0xFF))  # the CRC tells
    small = TraversabilityMap.perlin(octaves=3, seed=8, h=0.25, bounds=SMALL)[0]
    arrays = {"x": small.x, "y": small.y, "T": np.array(small.values), "params": np.array("{}")}
    np.savez_compressed(tmp_path / "deflated.npz", **arrays)
    deflated = (tmp_path / "deflated.npz").read_bytes()
    TraversabilityMap.load(tmp_path / "deflated.npz")  # readable as it is
    name_length, extra_length = struct.unpack("<HH", deflated[26:30])
    stream = 30 + name_length + extra_length
    for at in (stream, stream + 1, stream + 5):
        _load_error(flipped(deflated, at, 0xFF))


def test_load_an_npy_instead_of_an_npz(tmp_path):
    """ "`TraversabilityMap.load`: ... a `.npy` instead of `.npz` ...: a ValueError
    naming the file." """
    np.save(tmp_path / "map.npy", np.zeros((5, 5)))
    assert "not an .npz archive" in _load_error(tmp_path / "map.npy")
    shutil.copy(tmp_path / "map.npy", tmp_path / "renamed.npz")
    assert "not an .npz archive" in _load_error(tmp_path / "renamed.npz")


def _npy_header(shape: tuple[int, ...], descr: str = "<f8") -> bytes:
    text = repr({"descr": descr, "fortran_order": False, "shape": shape}).encode()
    text += b" " * (63 - (len(text) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text


@pytest.mark.parametrize(
    "shape", [(10**6, 10**6), (2**62, 2**62), (2**61 + 1, 8), (2**32, 2**32, 2**32)]
)
def test_load_a_header_that_declares_a_huge_array(tmp_path, shape):
    """ "`TraversabilityMap.load`: ... a header that declares a huge array: a
    ValueError naming the file." (products that wrap around int64 included)"""
    path = tmp_path / "huge.npz"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("T.npy", _npy_header(shape))
        archive.writestr("x.npy", _npy_header((4,)))
        archive.writestr("y.npy", _npy_header((4,)))
    message = _load_error(path)
    assert "declare" in message and "over the limit" in message, message

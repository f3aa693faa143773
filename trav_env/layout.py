"""Named layouts of packed float arrays, declared once for the packer and the kernel.

A :class:`Layout` names the fields of a flat array (a field may hold several entries).
Its :attr:`~Layout.at` is a namedtuple of the fields' offsets, which numba code reads as
compile-time constants (``settings[PHYSICS.at.tau1]``); Python code packs and reads the
same array through :meth:`~Layout.pack` and :meth:`~Layout.slice`.
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Layout"]


class Layout:
    """The fields of a packed array: ``Layout("physics", [("max_speed", 1), ...])``.

    Args:
        name: a label (and the namedtuple's type name).
        fields: ``(name, size)`` in order; a size is a positive number of entries.

    Attributes:
        at: namedtuple of each field's offset (and ``size``, the total), for numba code.
        sizes: field name -> number of entries.
    """

    def __init__(self, name: str, fields: Sequence[tuple[str, int]]) -> None:
        names = [field for field, _ in fields]
        if len(set(names)) != len(names) or "size" in names:
            raise ValueError(f"layout {name!r}: field names must be unique and not 'size'")
        offsets, offset = [], 0
        for field, size in fields:
            if int(size) < 1:
                raise ValueError(f"layout {name!r}: field {field!r} has size {size}")
            offsets.append(offset)
            offset += int(size)
        self.name = name
        self._fields = [(field, int(size)) for field, size in fields]
        self.names: tuple[str, ...] = tuple(names)
        self.sizes: dict[str, int] = {field: int(size) for field, size in fields}
        self.at = namedtuple(name, [*names, "size"])(*offsets, offset)
        self._where = {
            field: (start, int(size)) for (field, size), start in zip(fields, offsets, strict=True)
        }
        # pack's fast path: the single entries set by one fancy-index assignment
        self._scalars = [field for field, size in fields if int(size) == 1]
        self._scalar_at = np.array([self._where[f][0] for f in self._scalars], dtype=np.intp)
        self._arrays = [(field, self._where[field]) for field, size in fields if int(size) > 1]

    def __reduce__(self) -> tuple[Any, ...]:
        # the offsets' namedtuple type is made per layout: pickle the declaration instead
        return (Layout, (self.name, self._fields))

    @property
    def size(self) -> int:
        """Entries in all."""
        return int(self.at.size)

    def slice(self, field: str) -> slice:
        """The entries of ``field``."""
        start = getattr(self.at, field)
        return slice(start, start + self.sizes[field])

    def pack(self, **values: ArrayLike) -> NDArray[np.float64]:
        """A new float64 array with every field set from ``values`` (all fields required)."""
        if values.keys() != self._where.keys():
            missing = sorted(set(self.names) - set(values))
            unknown = sorted(set(values) - set(self.names))
            raise ValueError(f"layout {self.name!r}: missing {missing}, unknown {unknown}")
        out = np.empty(self.size)
        out[self._scalar_at] = [values[field] for field in self._scalars]
        for field, (start, size) in self._arrays:
            out[start : start + size] = np.ravel(values[field])
        return out

    def read(self, array: NDArray[Any]) -> dict[str, Any]:
        """The fields of ``array`` by name: floats for single entries, else arrays."""
        return {
            field: (float(array[self.slice(field)][0]) if size == 1 else array[self.slice(field)])
            for field, size in self.sizes.items()
        }

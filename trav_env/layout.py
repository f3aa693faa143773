"""Named layouts of packed float arrays, declared once for the packer and the kernel.

A :class:`Layout` names the fields of a flat float64 array (a field may hold several
entries, or another layout's fields). Python code packs and reads the array through
:meth:`~Layout.pack`, :meth:`~Layout.read` and :meth:`~Layout.slice`. Numba code reads it
by name: :attr:`~Layout.dtype` is a structured dtype of the same fields at the same
offsets, and :func:`record_view` makes the array's first entries one record of it, whose
fields read and write the array (a nested layout's field a sub-record, a field of several
entries a float64 subarray). A module-level helper per layout names it::

    _PHYSICS_DTYPE = PHYSICS.dtype

    @numba.njit(cache=True)
    def physics_view(settings):
        return record_view(settings, _PHYSICS_DTYPE)

    physics_view(settings).tau1

:attr:`~Layout.at`, the fields' offsets, serves numba code that hands a field's entries on
as an array (``settings[at.goal_x : at.goal_x + 2]``).
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Sequence
from typing import Any

import numpy as np
from numba import types
from numba.core import errors
from numba.extending import intrinsic, overload
from numpy.typing import ArrayLike, NDArray

__all__ = ["Layout", "record_view"]


class Layout:
    """The fields of a packed array: ``Layout("physics", [("max_speed", 1), ...])``.

    Args:
        name: a label (and the namedtuple's type name).
        fields: ``(name, size)`` in order; a size is a positive number of entries, or a
            :class:`Layout` whose fields the field holds (packed and read as an array of
            its size; a sub-record of :attr:`dtype`).

    Attributes:
        at: namedtuple of each field's offset (and ``size``, the total), for numba code.
        sizes: field name -> number of entries.
        dtype: the structured dtype of the fields (float64, a field of several entries a
            float64 subarray, a nested layout's field its record), at the offsets of
            :attr:`at` times 8 bytes; itemsize ``8 * size``.
    """

    def __init__(self, name: str, fields: Sequence[tuple[str, int | Layout]]) -> None:
        names = [field for field, _ in fields]
        if len(set(names)) != len(names) or "size" in names:
            raise ValueError(f"layout {name!r}: field names must be unique and not 'size'")
        offsets, offset, sizes, formats = [], 0, {}, []
        for field, size in fields:
            if isinstance(size, Layout):
                sizes[field] = size.size
                formats.append((field, size.dtype))
            elif int(size) < 1:
                raise ValueError(f"layout {name!r}: field {field!r} has size {size}")
            else:
                sizes[field] = int(size)
                formats.append((field, np.float64) if size == 1 else (field, np.float64, size))
            offsets.append(offset)
            offset += sizes[field]
        self.name = name
        self._fields = [
            (field, size if isinstance(size, Layout) else int(size)) for field, size in fields
        ]
        self.names: tuple[str, ...] = tuple(names)
        self.sizes: dict[str, int] = sizes
        self.at = namedtuple(name, [*names, "size"])(*offsets, offset)
        self.dtype: np.dtype[np.void] = np.dtype(formats)
        self._where = {
            field: (start, sizes[field]) for field, start in zip(names, offsets, strict=True)
        }
        # pack's fast path: the single entries set by one fancy-index assignment
        nested = {field for field, size in fields if isinstance(size, Layout)}
        self._scalars = [f for f in names if sizes[f] == 1 and f not in nested]
        self._scalar_at = np.array([self._where[f][0] for f in self._scalars], dtype=np.intp)
        self._arrays = [(f, self._where[f]) for f in names if f not in self._scalars]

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


def record_view(array: NDArray[np.float64], dtype: np.dtype[np.void]) -> np.void:
    """The first ``dtype.itemsize / 8`` entries of ``array`` (1-d, C-contiguous float64)
    as one record of ``dtype`` (a :attr:`Layout.dtype`) on the array's memory: its fields
    read and write the array while it lives. Callable from numba code (``dtype`` a global
    constant), where it costs no more than indexing.

    Raises:
        ValueError: ``array`` is not such an array or is shorter than the record (numba
            code: a non-C-contiguous or non-float64 array fails to compile).
    """
    size = dtype.itemsize // 8
    if not (
        isinstance(array, np.ndarray)
        and array.dtype == np.float64
        and array.ndim == 1
        and array.flags.c_contiguous
        and array.size >= size
    ):
        raise ValueError(
            f"record_view needs a 1-d C-contiguous float64 array of at least {size} entries, "
            f"got {type(array).__name__} {getattr(array, 'dtype', '')} "
            f"{getattr(array, 'shape', '')}"
        )
    return array[:size].view(dtype)[0]


@intrinsic
def _record_at(typingctx: Any, array: Any, dtype: Any) -> Any:
    """The record of ``dtype`` at the data pointer of ``array`` (no check)."""
    record = dtype.dtype

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        return builder.bitcast(data, context.get_value_type(record))

    return record(array, dtype), codegen


@overload(record_view, inline="always")
def _record_view(array: Any, dtype: Any) -> Any:
    if not (
        isinstance(array, types.Array)
        and array.ndim == 1
        and array.layout == "C"
        and array.dtype == types.float64
    ):
        raise errors.TypingError(f"record_view needs a 1-d C-contiguous float64 array, got {array}")
    if not (isinstance(dtype, types.DType) and isinstance(dtype.dtype, types.Record)):
        raise errors.TypingError(f"record_view needs a record dtype, got {dtype}")
    size = dtype.dtype.size // 8

    def impl(array: Any, dtype: Any) -> Any:
        if array.size < size:
            raise ValueError("record_view: the array is shorter than the record")
        return _record_at(array, dtype)

    return impl

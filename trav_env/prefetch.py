"""Software prefetch for numba code: ask the CPU to bring memory into cache ahead of use.

A vector env's step reads a few kilobytes scattered through each sub-env's episode row
(the header, the observation bounds, the map cells under the observation patch). With a
thousand rows those reads miss every cache level; :func:`prefetch` lets the step request
the next row's lines while it computes the current row's physics, so the misses overlap
the arithmetic instead of stalling it. A prefetch never faults and changes no value: a
kernel gives bitwise the same results with or without it.
"""

from __future__ import annotations

from typing import Any

import numba
from llvmlite import ir
from numba import types
from numba.core import errors
from numba.extending import intrinsic
from numpy.typing import NDArray

__all__ = ["prefetch", "prefetch_range"]

_LINE_BYTES = 64


@intrinsic
def prefetch(typingctx: Any, array: Any, index: Any) -> Any:
    """Prefetch the cache line of ``array.ravel()[index]`` (``array`` C-contiguous; numba
    code only) for reading, into every cache level (LLVM's ``llvm.prefetch``, locality 3).
    An ``index`` outside the array is harmless (a prefetch does not fault), but pointless."""
    if not (isinstance(array, types.Array) and array.layout == "C"):
        raise errors.TypingError(f"prefetch needs a C-contiguous array, got {array}")
    if not isinstance(index, types.Integer):
        raise errors.TypingError(f"prefetch needs an integer index, got {index}")

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        offset = context.cast(builder, args[1], signature.args[1], types.intp)
        byte = ir.IntType(8).as_pointer()
        address = builder.bitcast(builder.gep(data, [offset]), byte)
        i32 = ir.IntType(32)
        function = builder.module.declare_intrinsic(
            "llvm.prefetch", [byte], ir.FunctionType(ir.VoidType(), [byte, i32, i32, i32])
        )
        # read (0), keep in all cache levels (3), data cache (1)
        builder.call(
            function, [address, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)]
        )
        return context.get_dummy_value()

    return types.void(array, index), codegen


@numba.njit(cache=True)
def prefetch_range(array: NDArray[Any], start: int, stop: int) -> None:
    """Prefetch the cache lines of ``array.ravel()[start:stop]`` (numba code only)."""
    for k in range(start, stop, max(_LINE_BYTES // array.itemsize, 1)):
        prefetch(array, k)
    if stop > start:  # the last line, when the range does not start on a line's boundary
        prefetch(array, stop - 1)

"""numba's on-disk cache where no cache folder is writable.

The package's kernels are ``numba.njit(cache=True)``. numba keeps their machine code next
to the source (``__pycache__``) or in the user's cache folder (``~/.cache/numba``); where
neither is writable (a read-only install and a read-only home) it raises
``RuntimeError: cannot cache function ...: no locator available`` as the decorators run,
so ``import trav_env`` would fail. :func:`ensure_numba_cache` (run when this module is
imported, which ``trav_env/__init__.py`` does before any kernel is defined) asks numba
whether it can cache here and, if it cannot, points it at a private temporary folder
that is removed at exit: the kernels compile as usual and nothing outlives the process
(no cache, in effect).
"""

from __future__ import annotations

import atexit
import shutil
import tempfile

import numba

__all__ = ["ensure_numba_cache", "numba_can_cache"]


def _probe(x):  # pragma: no cover - never called, only decorated
    return x


def numba_can_cache() -> bool:
    """Whether numba finds a writable cache folder for this package's source files (its own
    rules: ``NUMBA_CACHE_DIR``, ``__pycache__``, the user's cache folder). Decorating
    compiles nothing."""
    try:
        numba.njit(cache=True)(_probe)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return False
    return True


def ensure_numba_cache() -> str | None:
    """Make ``cache=True`` kernels usable: if numba cannot cache here, set
    ``numba.config.CACHE_DIR`` to a new private temporary folder (removed at exit) and
    return it; else change nothing and return ``None``."""
    if numba_can_cache():
        return None
    try:
        folder = tempfile.mkdtemp(prefix="trav-env-numba-")
    except OSError:  # no writable temporary folder either: numba's own error follows
        return None
    atexit.register(shutil.rmtree, folder, True)
    numba.config.CACHE_DIR = folder
    return folder


ensure_numba_cache()

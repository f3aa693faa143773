"""The optional extras of the package, and the one-line error for a missing one.

The base install (``pip install trav-env``) runs the maps, the spline, the envs, the
planners and the classical agents. Training, SBX's JAX learners, datasets, Ray and IPOPT
each need an extra; a command or agent that needs one fails at once with
:class:`MissingExtraError`, whose message names the ``pip install`` line.
"""

from __future__ import annotations

import importlib.util

__all__ = ["EXTRAS", "MissingExtraError", "from_import_error", "require"]

#: extra -> the top-level modules it installs that the package imports.
EXTRAS: dict[str, tuple[str, ...]] = {
    "train": ("torch", "stable_baselines3", "sb3_contrib", "yaml", "tensorboard"),
    "data": ("minari", "pyarrow", "h5py"),
    "ray": ("ray",),
    "ipopt": ("casadi",),
    "jax": ("jax", "sbx"),
    "geo": ("rasterio",),
}


class MissingExtraError(ImportError):
    """An optional extra is not installed; the message says how to install it."""

    def __init__(self, extra: str, what: str, module: str) -> None:
        self.extra = extra
        super().__init__(
            f"{what} needs the {extra!r} extra (no module named {module!r}): "
            f'pip install "trav-env[{extra}]"',
            name=module,
        )


def _extra_of(module: str) -> str | None:
    top = module.split(".")[0]
    return next((extra for extra, names in EXTRAS.items() if top in names), None)


def require(extra: str, what: str) -> None:
    """Return if every module of ``extra`` imports; else raise :class:`MissingExtraError`
    naming ``what`` (e.g. ``"trav-env train"``, ``"agent ppo:run"``). Finds modules
    without importing them."""
    if extra not in EXTRAS:
        raise ValueError(f"unknown extra {extra!r}; known: {sorted(EXTRAS)}")
    for module in EXTRAS[extra]:
        if importlib.util.find_spec(module) is None:
            raise MissingExtraError(extra, what, module)


def from_import_error(err: ImportError, what: str) -> MissingExtraError | None:
    """The :class:`MissingExtraError` behind ``err`` (a module of an extra that is not
    installed), or None if ``err`` is about something else."""
    if isinstance(err, MissingExtraError):
        return err
    if not isinstance(err, ModuleNotFoundError) or not err.name:
        return None
    extra = _extra_of(err.name)
    return None if extra is None else MissingExtraError(extra, what, err.name.split(".")[0])

"""Configuration of the trav-env environments: documented defaults, merge and validation.

A configuration is a plain ``dict``. :func:`default_config` gives every key with
its default (the paper's values, section V); :func:`make_config` merges a user's
keys over them, rejects unknown keys (listing the valid ones) and raises
:class:`ValueError` naming the key and the bad value for any invalid entry, before
any heavy work. ``gym.make("trav_env:TravNav-v0", **user)`` goes through it.

The schema is data (:class:`ConfigSchema`), so a derived environment extends it
instead of copying it::

    TRACK_SCHEMA = TRAVNAV_SCHEMA.extend(
        options={"grace_time": Option(2.0, "success window after tf, s", nonnegative_float)},
        derived={"time_limit": lambda config: config["final_time"] + config["grace_time"]},
        checks=[check_time_limit_covers_grace_time],
    )

``TRAVNAV_SCHEMA.describe()`` prints the table of keys.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from trav_env.maps import DEFAULT_PERLIN_SCALE, check_bounds, grid_axes
from trav_env.scenarios import PAPER

__all__ = [
    "TRAVNAV_SCHEMA",
    "ConfigSchema",
    "Option",
    "default_config",
    "make_config",
]

Check = Callable[[Any], Any]
"""Validates one value and returns it normalised; raises ``ValueError(reason)`` otherwise."""
CrossCheck = Callable[[dict[str, Any]], None]
"""Validates a whole merged config; raises ``ValueError``."""
Derive = Callable[[dict[str, Any]], Any]
"""The value of a key left ``None``, from the checked config."""


# ---------------------------------------------------------------------------
# value checks (each returns the normalised value or raises ValueError with a reason)


def positive_float(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError("must be a positive number")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError("must be a positive finite number")
    return v


def nonnegative_float(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError("must be a non-negative number")
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise ValueError("must be a non-negative finite number")
    return v


def unit_interval(value: Any) -> float:
    v = nonnegative_float(value)
    if v > 1.0:
        raise ValueError("must lie in [0, 1]")
    return v


def positive_int(value: Any) -> int:
    if isinstance(value, bool) or not hasattr(value, "__index__"):
        raise ValueError("must be an integer >= 1")
    v = int(value)
    if v < 1:
        raise ValueError("must be an integer >= 1")
    return v


def one_of(*choices: Any) -> Check:
    def check(value: Any) -> Any:
        if value not in choices:
            raise ValueError(f"must be one of {list(choices)}")
        return value

    return check


def optional(check: Check) -> Check:
    def wrapped(value: Any) -> Any:
        return None if value is None else check(value)

    return wrapped


def _seed(value: Any) -> int:
    if isinstance(value, bool) or not hasattr(value, "__index__") or int(value) < 0:
        raise ValueError(f"terrain seeds must be non-negative integers, got {value!r}")
    return int(value)


def terrain_seeds_check(value: Any) -> range | list[int]:
    """None, a ``range``, a ``(low, high)`` tuple (= ``range(low, high)``) or a list of seeds."""
    if isinstance(value, range):
        if len(value) == 0 or value.start < 0:
            raise ValueError("a range must be non-empty and non-negative")
        return value
    if isinstance(value, tuple):
        if len(value) != 2:
            raise ValueError(
                "a tuple must be (low, high), the seed range [low, high); "
                "use a list for explicit seeds"
            )
        low, high = _seed(value[0]), _seed(value[1])
        if high <= low:
            raise ValueError("(low, high) needs low < high")
        return range(low, high)
    if isinstance(value, list):
        if not value:
            raise ValueError("a list of seeds must not be empty")
        return [_seed(v) for v in value]
    raise ValueError("must be None, a list of seeds, a (low, high) tuple or a range")


# ---------------------------------------------------------------------------
# the schema


@dataclass(frozen=True)
class Option:
    """One configuration key: its default, a one-line doc (with units) and its check."""

    default: Any
    doc: str
    check: Check


class ConfigSchema:
    """Keys, defaults, per-key checks and whole-config checks of an environment.

    Args:
        options: key -> :class:`Option`.
        checks: functions run on the merged config after the per-key checks and the
            derived values, in order (relations between keys).
        derived: key -> function giving its value when it is ``None`` (after the
            per-key checks, before ``checks``).
    """

    def __init__(
        self,
        options: Mapping[str, Option],
        checks: Sequence[CrossCheck] = (),
        derived: Mapping[str, Derive] | None = None,
    ) -> None:
        self.options: dict[str, Option] = dict(options)
        self.checks: tuple[CrossCheck, ...] = tuple(checks)
        self.derived: dict[str, Derive] = dict(derived or {})

    def extend(
        self,
        options: Mapping[str, Option] | None = None,
        defaults: Mapping[str, Any] | None = None,
        checks: Iterable[CrossCheck] = (),
        derived: Mapping[str, Derive] | None = None,
    ) -> ConfigSchema:
        """A new schema with extra ``options``, changed ``defaults``, extra ``checks`` and
        new or replaced ``derived`` values."""
        merged = dict(self.options)
        for key, option in (options or {}).items():
            if key in merged:
                raise ValueError(f"option {key!r} already exists; change its default via defaults=")
            merged[key] = option
        for key, default in (defaults or {}).items():
            if key not in merged:
                raise ValueError(f"cannot change the default of unknown option {key!r}")
            old = merged[key]
            merged[key] = Option(default, old.doc, old.check)
        for key in derived or {}:
            if key not in merged:
                raise ValueError(f"cannot derive unknown option {key!r}")
        return ConfigSchema(merged, (*self.checks, *checks), {**self.derived, **(derived or {})})

    def defaults(self) -> dict[str, Any]:
        """Every key with its default value (derived defaults such as ``time_limit`` resolved)."""
        return self.make({})

    def make(self, user: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Merge ``user`` over the defaults and validate; returns a new dict."""
        user = dict(user or {})
        unknown = sorted(set(user) - set(self.options))
        if unknown:
            raise ValueError(
                f"unknown config key(s) {unknown}; valid keys are {sorted(self.options)}"
            )
        config: dict[str, Any] = {}
        for key, option in self.options.items():
            value = user.get(key, option.default)
            try:
                config[key] = option.check(value)
            except ValueError as err:
                raise ValueError(f"invalid config {key}={value!r}: {err}") from None
        for key, derive in self.derived.items():
            if config[key] is None:
                config[key] = derive(config)
        for check in self.checks:
            check(config)
        return config

    def describe(self) -> str:
        """A plain-text table of the keys, defaults and docs."""
        width = max(len(k) for k in self.options)
        lines = [
            f"{key:<{width}}  {option.default!r:<22}  {option.doc}"
            for key, option in self.options.items()
        ]
        return "\n".join(lines)


def _check_relations(config: dict[str, Any]) -> None:
    """Relations between TravNav keys."""
    if not config["tau0"] < config["tau1"]:
        raise ValueError(
            f"invalid config tau0={config['tau0']!r}, tau1={config['tau1']!r}: need tau0 < tau1"
        )
    if not config["epsilon"] < config["tau1"]:
        raise ValueError(
            f"invalid config epsilon={config['epsilon']!r}: the margin must be below "
            f"tau1={config['tau1']!r}"
        )
    b = config["bounds"]
    try:
        nodes = grid_axes(b, config["h"])
    except ValueError as err:
        raise ValueError(f"invalid config h={config['h']!r} for bounds {b}: {err}") from None
    for axis, axis_nodes in zip("xy", nodes, strict=True):
        if axis_nodes.size < 5:
            raise ValueError(
                f"invalid config h={config['h']!r}: the {axis} extent "
                f"{axis_nodes[-1] - axis_nodes[0]:g} m of bounds must be at least 4 grid steps"
            )
    if config["min_distance"] > math.hypot(b[1] - b[0], b[3] - b[2]):
        raise ValueError(
            f"invalid config min_distance={config['min_distance']!r}: longer than the "
            f"domain diagonal"
        )


_limits = PAPER["limits"]

#: The configuration of ``TravNav-v0``. Physical defaults are the paper's (section V).
TRAVNAV_SCHEMA = ConfigSchema(
    {
        # scenario
        "scenario": Option(
            "random",
            "'random' (new terrain each reset) or 'paper' (sec. V map)",
            one_of("random", "paper"),
        ),
        "bounds": Option(
            PAPER["bounds"], "domain (x_min, x_max, y_min, y_max) of random maps, m", check_bounds
        ),
        "h": Option(PAPER["h"], "map grid spacing h, m", positive_float),
        "octaves": Option(PAPER["octaves"], "Perlin octaves of random terrains", positive_int),
        "terrain_scale": Option(
            DEFAULT_PERLIN_SCALE, "Perlin length scale of random terrains, m", positive_float
        ),
        "terrain_seeds": Option(
            None,
            "None (any seed), a list of seeds, or (low, high) = range",
            optional(terrain_seeds_check),
        ),
        "min_distance": Option(
            8.0, "least start-goal distance of random scenarios, m", nonnegative_float
        ),
        "border_margin": Option(
            1.0, "least distance of random start/goal to the border, m", nonnegative_float
        ),
        "fit": Option(
            "paper",
            "B-spline fit of the perceived map: 'paper' or 'interpolate'",
            one_of("paper", "interpolate"),
        ),
        # robot and time
        "final_time": Option(8.0, "tf of the paper's problem, s", positive_float),
        "num_intervals": Option(
            PAPER["num_intervals"], "N; control period dt = tf / N", positive_int
        ),
        "substeps": Option(
            2,
            "substeps per control period: resolution of the NTA, bounds and "
            "goal checks (the Dubins integration is exact)",
            positive_int,
        ),
        "max_speed": Option(_limits.max_speed, "unconstrained top speed, m/s", positive_float),
        "omega_max": Option(_limits.omega_max, "largest |turn rate|, rad/s", positive_float),
        "speed_gain": Option(_limits.speed_gain, "K of eq. (9)", nonnegative_float),
        "tau0": Option(_limits.tau0, "T below which speed is unrestricted", unit_interval),
        "tau1": Option(
            _limits.tau1, "T above which ground is non-traversable (NTA)", unit_interval
        ),
        "epsilon": Option(
            PAPER["epsilon"],
            "spline error margin (eq. 15); random maps connect start and goal below tau1 - epsilon",
            nonnegative_float,
        ),
        "speed_limit_mode": Option(
            "clip", "'clip' u1 to eq. (9) or 'penalize' the excess", one_of("clip", "penalize")
        ),
        "goal_tolerance": Option(0.5, "success radius around the goal position, m", positive_float),
        "time_limit": Option(
            None,
            "episode time budget, s (None: derived; TravNav-v0: 2 * final_time)",
            optional(positive_float),
        ),
        # reward
        "w_control": Option(
            0.05, "weight of (u1^2 + u2^2) dt in the stage cost", nonnegative_float
        ),
        "w_traversability": Option(1.0, "weight of T dt in the stage cost", nonnegative_float),
        "w_progress": Option(
            1.0, "reward per metre of decrease of the goal distance", nonnegative_float
        ),
        "success_bonus": Option(10.0, "reward on reaching the goal", nonnegative_float),
        "nta_penalty": Option(10.0, "penalty on entering the NTA", nonnegative_float),
        "out_of_bounds_penalty": Option(10.0, "penalty on leaving the bounds", nonnegative_float),
        "w_speed_excess": Option(
            1.0, "penalize mode: penalty per (m/s over the limit) * s", nonnegative_float
        ),
        # observation and rendering
        "obs_mode": Option(
            "vector", "'vector' (Box) or 'goal' (Dict for HER)", one_of("vector", "goal")
        ),
        "patch_size": Option(
            9, "egocentric map patch is patch_size x patch_size samples", positive_int
        ),
        "patch_spacing": Option(0.6, "spacing of the patch samples, m", positive_float),
        "render_mode": Option(
            None, "None, 'rgb_array' or 'human'", one_of(None, "rgb_array", "human")
        ),
        "render_size": Option(480, "side of rendered frames, pixels", positive_int),
    },
    checks=[_check_relations],
    derived={"time_limit": lambda config: 2.0 * config["final_time"]},
)


def default_config() -> dict[str, Any]:
    """Every ``TravNav-v0`` key with its default value."""
    return TRAVNAV_SCHEMA.defaults()


def make_config(user: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Merge ``user`` over the ``TravNav-v0`` defaults and validate (see :class:`ConfigSchema`)."""
    return TRAVNAV_SCHEMA.make(user)

"""Configuration of the trav-env environments: documented defaults, merge and validation.

A configuration is a plain ``dict``. :func:`default_config` gives every key with
its default (the paper's values, section V); :func:`make_config` merges a user's
keys over them, rejects unknown keys (listing the valid ones) and raises
:class:`ValueError` naming the key and the bad value for any invalid entry, before
any heavy work. ``gym.make("trav_env:TravNav-v1", **user)`` goes through it.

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
import numbers
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from trav_env.dem import check_terrain_source, terrain_family
from trav_env.maps import DEFAULT_PERLIN_SCALE, check_bounds, check_perlin_range, grid_axes
from trav_env.paper import PAPER
from trav_env.suites import SPLITS, split_seeds

#: Terrain seeds lie in ``[0, SEED_LIMIT)``.
SEED_LIMIT = 2**63

__all__ = [
    "MAX_ENV_MAP_NODES",
    "MAX_PERIODS",
    "SEED_LIMIT",
    "TRAVNAV_SCHEMA",
    "ConfigSchema",
    "Option",
    "check_seed",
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


def _real(value: Any, what: str) -> float:
    """``value`` as a float if it is a real number (numpy scalars included, bools not)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"must be {what}")
    try:
        return float(value)
    except OverflowError:  # an integer beyond float's range
        raise ValueError(f"must be {what}, finite") from None


def positive_float(value: Any) -> float:
    v = _real(value, "a positive number")
    if not (math.isfinite(v) and v > 0):
        raise ValueError("must be a positive finite number")
    return v


def nonnegative_float(value: Any) -> float:
    v = _real(value, "a non-negative number")
    if not (math.isfinite(v) and v >= 0):
        raise ValueError("must be a non-negative finite number")
    return v


def unit_interval(value: Any) -> float:
    v = nonnegative_float(value)
    if v > 1.0:
        raise ValueError("must lie in [0, 1]")
    return v


def positive_int(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError("must be an integer >= 1")
    v = int(value)
    if v < 1:
        raise ValueError("must be an integer >= 1")
    return v


def nonnegative_int(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError("must be an integer >= 0")
    v = int(value)
    if v < 0:
        raise ValueError("must be an integer >= 0")
    return v


def at_most(check: Check, high: float, low: float | None = None) -> Check:
    """``check``, then ``low <= value <= high`` (the documented limits of a key)."""

    def bounded(value: Any) -> Any:
        v = check(value)
        if v is not None and not (v <= high and (low is None or v >= low)):  # NaN too
            span = f"in [{low:g}, {high:g}]" if low is not None else f"at most {high:g}"
            raise ValueError(f"must be {span} (the documented limit)")
        return v

    bounded.limits = (low, high)  # type: ignore[attr-defined]
    return bounded


def boolean(value: Any) -> bool:
    """``value`` as a bool if it is one (numpy's included; 0 and 1 are not)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError("must be True or False")
    return bool(value)


def one_of(*choices: Any) -> Check:
    def check(value: Any) -> Any:
        if value not in choices:
            raise ValueError(f"must be one of {list(choices)}")
        return value

    return check


def path_string(value: Any) -> str:
    """A file path (a string or an ``os.PathLike``) as a string."""
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if not isinstance(value, str) or not value:
        raise ValueError("must be a file path")
    return value


def optional(check: Check) -> Check:
    def wrapped(value: Any) -> Any:
        return None if value is None else check(value)

    wrapped.limits = getattr(check, "limits", None)  # type: ignore[attr-defined]
    return wrapped


def _seed(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"terrain seeds must be integers, got {value!r}")
    if not 0 <= int(value) < SEED_LIMIT:
        raise ValueError(f"terrain seeds must lie in [0, 2^63), got {value!r}")
    return int(value)


def terrain_seeds_check(value: Any) -> range | list[int]:
    """A split name (``"train"``, ``"val"``, ``"test"``) or its first ``n`` seeds
    (``"train:1000"``, the form a YAML config can write), a ``range``, a ``(low, high)``
    tuple (= ``range(low, high)``) or a list of seeds; None is the ``train`` split. A DEM
    split (``"dem-test"``) or a mix (``"train+dem-train"``) is a :mod:`trav_env.dem` family."""
    if value is None:
        return SPLITS["train"]
    if isinstance(value, str):
        family = terrain_family(value, terrain_seeds_check)
        if family is not None:
            return family
        name, colon, count = value.partition(":")
        seeds = split_seeds(name)
        if not colon:
            return seeds
        if not (count.isdecimal() and 1 <= int(count) <= len(seeds)):
            raise ValueError(
                f"'{name}:n' needs n a whole number in [1, {len(seeds)}] (the split's size)"
            )
        return seeds[: int(count)]
    if isinstance(value, range):
        if len(value) == 0 or value.start < 0 or value.stop > SEED_LIMIT:
            raise ValueError("a range must be non-empty and within [0, 2^63)")
        return value
    if isinstance(value, tuple):
        if len(value) != 2:
            raise ValueError(
                "a tuple must be (low, high), the seed range [low, high); "
                "use a list for explicit seeds"
            )
        low = _seed(value[0])
        if isinstance(value[1], bool) or not isinstance(value[1], numbers.Integral):
            raise ValueError(f"(low, high) needs integers, got {value!r}")
        high = int(value[1])
        if not low < high <= SEED_LIMIT:
            raise ValueError(f"(low, high) needs low < high <= 2^63, got {value!r}")
        return range(low, high)
    if isinstance(value, list):
        if not value:
            raise ValueError("a list of seeds must not be empty")
        return [_seed(v) for v in value]
    raise ValueError("must be None, a split name, a list of seeds, a (low, high) tuple or a range")


def _finite_floats(value: Any) -> Any:
    """``value`` (a checked config value) if every float in it is finite, at any nesting
    of tuples and lists; ValueError otherwise. Every key of a schema passes through it, so
    no float key takes NaN or an infinity whatever its own check."""
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError("must be a finite number")
    elif isinstance(value, (tuple, list)):
        for item in value:
            _finite_floats(item)
    return value


def check_seed(value: Any, what: str = "seed") -> int | None:
    """A reset seed: ``None`` or a non-negative integer (numpy's included, as a Python
    ``int``); ValueError naming ``what`` and the value otherwise (a bool is not a seed)."""
    if value is None or (type(value) is int and value >= 0):
        return value
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{what} must be None or a non-negative integer, got {value!r}")
    if value < 0:
        raise ValueError(f"{what} must be None or a non-negative integer, got {value!r}")
    return int(value)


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
                config[key] = _finite_floats(option.check(value))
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


#: Largest map of an environment, nodes (512 x 512): its reset and memory stay bounded.
MAX_ENV_MAP_NODES = 2**18
#: Largest number of control periods of an episode.
MAX_PERIODS = 10**6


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
    if config["scenario"] == "paper" and tuple(b) != PAPER.bounds:
        raise ValueError(
            f"invalid config bounds={b!r}: scenario='paper' is the paper's domain "
            f"{PAPER.bounds}; use scenario='random' (or reset options) for other bounds"
        )
    try:
        nodes = grid_axes(b, config["h"])
    except ValueError as err:
        raise ValueError(f"invalid config h={config['h']!r} for bounds {b}: {err}") from None
    if nodes[0].size * nodes[1].size > MAX_ENV_MAP_NODES:
        raise ValueError(
            f"invalid config h={config['h']!r}: a {nodes[0].size} x {nodes[1].size} map over "
            f"bounds {b}, more than MAX_ENV_MAP_NODES = {MAX_ENV_MAP_NODES} nodes"
        )
    for axis, axis_nodes in zip("xy", nodes, strict=True):
        if axis_nodes.size < 5:
            raise ValueError(
                f"invalid config h={config['h']!r}: the {axis} extent "
                f"{axis_nodes[-1] - axis_nodes[0]:g} m of bounds must be at least 4 grid steps"
            )
    margin = config["border_margin"]
    inner_x, inner_y = b[1] - b[0] - 2 * margin, b[3] - b[2] - 2 * margin
    if inner_x < 0 or inner_y < 0:
        raise ValueError(
            f"invalid config border_margin={margin!r}: no ground is left inside bounds {b}"
        )
    if config["min_distance"] > math.hypot(inner_x, inner_y):
        raise ValueError(
            f"invalid config min_distance={config['min_distance']!r}: longer than the "
            f"diagonal {math.hypot(inner_x, inner_y):.3g} m of the bounds less border_margin, "
            "so no random scenario exists"
        )
    if config["scenario"] == "random":
        _check_random_scenarios_exist(config, nodes)
    if config["goal_tolerance"] > math.hypot(b[1] - b[0], b[3] - b[2]):
        raise ValueError(
            f"invalid config goal_tolerance={config['goal_tolerance']!r}: larger than the domain"
        )
    periods = math.ceil(config["time_limit"] / (config["final_time"] / config["num_intervals"]))
    if periods > MAX_PERIODS:
        raise ValueError(
            f"invalid config time_limit={config['time_limit']!r}: {periods} control periods, "
            f"more than MAX_PERIODS = {MAX_PERIODS}"
        )
    if config["progress_metric"] == "geodesic" and config["obs_mode"] == "goal":
        raise ValueError(
            "invalid config progress_metric='geodesic' with obs_mode='goal': HER recomputes "
            "the progress for other goals, which needs the straight-line distance"
        )
    if config["geodesic_observation"] and config["progress_metric"] != "geodesic":
        raise ValueError(
            "invalid config geodesic_observation=True with progress_metric="
            f"{config['progress_metric']!r}: the observed field is the geodesic progress "
            "metric's; set progress_metric='geodesic'"
        )
    if abs(config["steering_bias"]) > config["omega_max"]:
        raise ValueError(
            f"invalid config steering_bias={config['steering_bias']!r}: beyond omega_max"
        )


def _check_random_scenarios_exist(config: dict[str, Any], nodes: tuple[Any, Any]) -> None:
    """What :func:`~trav_env.scenarios.random_scenario` needs of any terrain: grid nodes
    with ``T < tau0`` (so ``tau0 > 0``, as ``T >= 0``), at least ``border_margin`` inside
    the bounds, two of them ``min_distance`` apart, joined through ground with ``T < tau1 -
    epsilon`` (so ``epsilon <= tau1 - tau0``: lower free ground than the endpoints' own
    threshold leaves hardly any terrain such a pair); Perlin terrains that float32 can draw
    over the bounds. Otherwise every reset would raise."""
    try:
        check_perlin_range(config["bounds"], config["octaves"], config["terrain_scale"])
    except ValueError as err:
        raise ValueError(f"invalid config for random terrains: {err}") from None
    if config["tau0"] <= 0.0:
        raise ValueError(
            f"invalid config tau0={config['tau0']!r}: random starts and goals are nodes with "
            "T < tau0, and T >= 0, so no random scenario exists"
        )
    if config["epsilon"] > config["tau1"] - config["tau0"]:
        raise ValueError(
            f"invalid config epsilon={config['epsilon']!r}: random scenarios join a start and "
            f"a goal (nodes with T < tau0 = {config['tau0']!r}) through ground with T < tau1 - "
            f"epsilon, so epsilon must be at most tau1 - tau0 = "
            f"{config['tau1'] - config['tau0']:.6g}; above it hardly any terrain has such a "
            "pair and resets fail"
        )
    m = config["border_margin"]
    x, y = nodes
    x = x[(x >= x[0] + m) & (x <= x[-1] - m)]
    y = y[(y >= y[0] + m) & (y <= y[-1] - m)]
    reach = math.hypot(x[-1] - x[0], y[-1] - y[0]) if x.size and y.size else 0.0
    if x.size * y.size < 2 or reach < config["min_distance"]:
        raise ValueError(
            f"invalid config border_margin={m!r}, min_distance={config['min_distance']!r}: "
            f"the {x.size} x {y.size} grid nodes at least border_margin inside the bounds are "
            f"at most {reach:.3g} m apart, so no random scenario exists"
        )


def _weight(doc: str, default: float) -> Option:
    return Option(default, doc, at_most(nonnegative_float, 1e6))


#: The configuration of ``TravNav-v1``. Physical defaults are the paper's (section V); each
#: key's limits are in its description (``TRAVNAV_SCHEMA.describe()``).
TRAVNAV_SCHEMA = ConfigSchema(
    {
        # scenario
        "scenario": Option(
            "random",
            "'random' (new terrain each reset) or 'paper' (sec. V map)",
            one_of("random", "paper"),
        ),
        "bounds": Option(
            PAPER.bounds, "domain (x_min, x_max, y_min, y_max) of random maps, m", check_bounds
        ),
        "h": Option(PAPER.h, "map grid spacing h, m", positive_float),
        "octaves": Option(
            PAPER.octaves, "Perlin octaves of random terrains (<= 12)", at_most(positive_int, 12)
        ),
        "terrain_scale": Option(
            DEFAULT_PERLIN_SCALE,
            "Perlin length scale of random terrains, m (0.1 to 1000)",
            at_most(positive_float, 1000.0, 0.1),
        ),
        "terrain_seeds": Option(
            None,
            "terrain seeds: a split ('train', 'val', 'test'), its first n ('train:1000'), a "
            "list, (low, high) or a range; None: 'train'; real terrain: 'dem-train', "
            "'dem-val', 'dem-test'; a mix drawn uniformly: 'train+dem-train'",
            terrain_seeds_check,
        ),
        "min_distance": Option(
            8.0, "least start-goal distance of random scenarios, m", nonnegative_float
        ),
        "border_margin": Option(
            1.0, "least distance of random start/goal to the border, m", nonnegative_float
        ),
        "episode_pool": Option(
            None,
            "draw each reset's scenario among episodes 0..n-1 of the terrain_seeds suite "
            "(reset(seed=i) of a pool-less env), so a planned-ahead reference store covers "
            "them all; None: a new scenario each reset (<= 10^7)",
            optional(at_most(positive_int, 10**7)),
        ),
        "terrain_bank": Option(
            0,
            "keep the last n random terrains made in memory, shared by the process's envs "
            "(LRU, about 50 kB each at the default grid): a terrain drawn again is not made "
            "anew, bitwise the same; with terrain_seeds n seeds, a bank of them (<= 10^5)",
            at_most(nonnegative_int, 10**5),
        ),
        "dem_path": Option(
            None,
            "a DEM file (GeoTIFF, .npy, .npz: trav_env.dem.read_dem) whose window over the "
            "bounds is every random scenario's terrain (terrain_seeds unused); None: none",
            optional(path_string),
        ),
        "dem_cell_size": Option(
            None,
            "metres per DEM cell (needed for arrays and GeoTIFFs without a CRS)",
            optional(positive_float),
        ),
        "dem_scale": Option(
            1.0,
            "env metres per DEM metre, elevation too (slopes kept)",
            at_most(positive_float, 1e6),
        ),
        "fit": Option(
            "paper",
            "B-spline fit of the perceived map: 'paper' or 'interpolate'",
            one_of("paper", "interpolate"),
        ),
        # robot and time
        "final_time": Option(
            PAPER.final_time, "tf of the paper's problem, s (<= 1000)", at_most(positive_float, 1e3)
        ),
        "num_intervals": Option(
            PAPER.num_intervals,
            "N; control period dt = tf / N (<= 10000)",
            at_most(positive_int, 10_000),
        ),
        "max_speed": Option(
            PAPER.max_speed, "unconstrained top speed, m/s (<= 100)", at_most(positive_float, 100.0)
        ),
        "omega_max": Option(
            PAPER.omega_max, "largest |turn rate|, rad/s (<= 100)", at_most(positive_float, 100.0)
        ),
        "speed_gain": Option(
            PAPER.speed_gain, "K of eq. (9) (<= 1000)", at_most(nonnegative_float, 1e3)
        ),
        "tau0": Option(PAPER.tau0, "T below which speed is unrestricted", unit_interval),
        "tau1": Option(PAPER.tau1, "T above which ground is non-traversable (NTA)", unit_interval),
        "epsilon": Option(
            PAPER.epsilon,
            "spline error margin (eq. 15); random maps connect start and goal below tau1 - "
            "epsilon (so scenario='random' needs epsilon <= tau1 - tau0)",
            nonnegative_float,
        ),
        "speed_limit_mode": Option(
            "clip", "'clip' u1 to eq. (9) or 'penalize' the excess", one_of("clip", "penalize")
        ),
        "speed_limit_sampling": Option(
            "continuous",
            "'continuous': eq. (9) along the whole path; 'node': at the period's start, held "
            "(the paper's discrete constraint)",
            one_of("continuous", "node"),
        ),
        "integration_step": Option(
            0.05,
            "longest integration piece, m (0.001 to 1)",
            at_most(positive_float, 1.0, 1e-3),
        ),
        "speed_tolerance": Option(
            0.01,
            "step-size control of the speed profile, m/s (1e-4 to 1)",
            at_most(positive_float, 1.0, 1e-4),
        ),
        "event_tolerance": Option(
            1e-4,
            "localisation of NTA, bounds and goal events along the path, m (1e-6 to 0.01)",
            at_most(positive_float, 1e-2, 1e-6),
        ),
        "steering_bias": Option(
            0.0,
            "constant added to the commanded turn rate (a perturbation), rad/s",
            at_most(lambda v: _real(v, "a number"), 100.0, -100.0),
        ),
        "goal_tolerance": Option(0.5, "success radius around the goal position, m", positive_float),
        "time_limit": Option(
            None,
            "episode time budget, s, rounded up to whole periods (None: derived; TravNav: "
            "2 * final_time)",
            optional(at_most(positive_float, 1e5)),
        ),
        # reward: the weight of each term of trav_env.envs.kernel.REWARD_TERMS
        "control_cost": _weight("weight of -(u1^2 + u2^2) dt (the paper's stage cost)", 1.0),
        "traversability_cost": _weight("weight of -T dt (the paper's stage cost)", 1.0),
        "speed_excess_cost": _weight(
            "penalize mode: weight of -integral of max(u1 - limit, 0) dt", 10.0
        ),
        "progress_reward": _weight("reward per metre of decrease of the goal distance", 3.0),
        "progress_metric": Option(
            "euclidean",
            "distance of the progress reward: 'euclidean' (straight line) or 'geodesic' "
            "(shortest path through free ground; vector obs mode only)",
            one_of("euclidean", "geodesic"),
        ),
        "success_reward": _weight("reward on reaching the goal", 40.0),
        "nta_penalty": _weight("penalty on entering the NTA", 40.0),
        "out_of_bounds_penalty": _weight("penalty on leaving the bounds", 40.0),
        "timeout_penalty": _weight("penalty at the time limit without success", 40.0),
        # observation and rendering
        "obs_mode": Option(
            "vector", "'vector' (Box) or 'goal' (Dict for HER)", one_of("vector", "goal")
        ),
        "patch_size": Option(
            9,
            "egocentric map patch is patch_size x patch_size samples (<= 64)",
            at_most(positive_int, 64),
        ),
        "patch_spacing": Option(
            0.6, "spacing of the patch samples, m (<= 100)", at_most(positive_float, 100.0)
        ),
        "coarse_patch_size": Option(
            0,
            "second, coarse patch of the map max-pooled over its cells: samples per side "
            "(0: none; <= 64)",
            at_most(nonnegative_int, 64),
        ),
        "coarse_patch_spacing": Option(
            1.8, "spacing of the coarse patch, m (<= 100)", at_most(positive_float, 100.0)
        ),
        "geodesic_observation": Option(
            False,
            "append the geodesic field's descent direction (body frame) and the geodesic "
            "distance to the goal to the observation (needs progress_metric='geodesic')",
            boolean,
        ),
        "render_mode": Option(
            None, "None, 'rgb_array' or 'human'", one_of(None, "rgb_array", "human")
        ),
        "render_size": Option(
            480, "side of rendered frames, pixels (16 to 4096)", at_most(positive_int, 4096, 16)
        ),
    },
    checks=[_check_relations, check_terrain_source],
    derived={"time_limit": lambda config: 2.0 * config["final_time"]},
)


def default_config() -> dict[str, Any]:
    """Every ``TravNav-v1`` key with its default value."""
    return TRAVNAV_SCHEMA.defaults()


def make_config(user: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Merge ``user`` over the ``TravNav-v1`` defaults and validate (see :class:`ConfigSchema`)."""
    return TRAVNAV_SCHEMA.make(user)

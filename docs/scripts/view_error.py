"""How far the true terrain rises above what the safety filter perceives, near ``tau1``.

Usage::

    python docs/scripts/view_error.py [--terrains 40] [--oversample 6] [--band 0.05]

On ``--terrains`` scenarios of ``TravNav-v1``'s ``train`` split (``reset(seed=k)``, ``k`` from
10,000), at ``--oversample`` points per map cell and axis where the true traversability is
within ``--band`` of ``tau1``, it measures ``T_true - T_perceived`` for two ways of reading
the map: its bilinear interpolation (the env's raster terrain of a map) and
:func:`trav_env.baselines.safety.map_view` (the safety filter's). It prints JSON: for each,
the quantiles of the difference and the share of points that a margin covers (``T_true <=
T_perceived + margin``). The safety filter's margin is read against these figures; the
``val`` suite, not these, chooses it.
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np

import trav_env  # noqa: F401 (registers the envs)
from trav_env.baselines.safety import map_view
from trav_env.maps import RasterTerrain

QUANTILES = (0.5, 0.9, 0.99, 0.999, 1.0)
MARGINS = (0.0, 0.005, 0.01, 0.02)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--terrains", type=int, default=40)
    parser.add_argument("--oversample", type=int, default=6)
    parser.add_argument("--band", type=float, default=0.05)
    args = parser.parse_args()
    if args.terrains < 1 or args.oversample < 1 or not 0 < args.band < 1:
        parser.error("--terrains and --oversample must be >= 1, --band in (0, 1)")
    env = gym.make("TravNav-v1")
    tau1 = float(env.unwrapped.limits.tau1)
    excess: dict[str, list[np.ndarray]] = {"bilinear": [], "map_view": []}
    for k in range(args.terrains):
        env.reset(seed=10_000 + k)
        scenario = env.unwrapped.scenario
        m = scenario.map
        offsets = (np.arange(args.oversample) + 0.5) / args.oversample
        px = (m.x[:-1, None] + m.h * offsets).ravel()
        py = (m.y[:-1, None] + m.h * offsets).ravel()
        gx, gy = np.meshgrid(px, py, indexing="ij")
        true = scenario.terrain(gx, gy)
        near = np.abs(true - tau1) <= args.band
        view = map_view(m)
        perceived = {
            "bilinear": m.terrain()(gx, gy),
            "map_view": RasterTerrain(view.values, view.x, view.y)(gx, gy),
        }
        for name, values in perceived.items():
            excess[name].append((true - values)[near])
    result: dict[str, object] = {
        "split": "train",
        "terrains": args.terrains,
        "oversample": args.oversample,
        "band": args.band,
        "tau1": tau1,
    }
    for name, parts in excess.items():
        e = np.concatenate(parts)
        result[name] = {
            "points": int(e.size),
            "quantiles": {str(q): round(float(np.quantile(e, q)), 5) for q in QUANTILES},
            "covered": {str(m): round(float(np.mean(e <= m)), 5) for m in MARGINS},
        }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

"""trav-env: rough-terrain robot navigation with B-spline traversability maps.

Importing the package registers its Gymnasium environments (``TravNav-v1``, ...).
"""

from importlib.metadata import version

from trav_env import _numba  # noqa: F401  (first: numba can cache before any kernel)
from trav_env.dynamics import DubinsCar, VehicleModel
from trav_env.maps import PerlinTerrain, RasterTerrain, Terrain, TraversabilityMap
from trav_env.registration import register_envs
from trav_env.robot import RobotLimits
from trav_env.scenarios import Scenario, paper_scenario, random_scenario
from trav_env.spline import BSplineSurface

__version__ = version("trav-env")

register_envs()

__all__ = [
    "BSplineSurface",
    "DubinsCar",
    "PerlinTerrain",
    "RasterTerrain",
    "RobotLimits",
    "Scenario",
    "Terrain",
    "TraversabilityMap",
    "VehicleModel",
    "paper_scenario",
    "random_scenario",
]

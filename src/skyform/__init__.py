"""skyform: collision-free 3D paths for formation drone light shows.

The paper's artificial potential field planner (traditional and improved) with leader-follower
formation control. See ``docs/method.md`` for every equation and where it lives.
"""

from .field import field, field_terms
from .obstacles import Cone, Cylinder, clearance, paper_distance
from .params import Method, Params
from .planner import Planner, PlanResult, plan
from .results import load_result, save_result
from .scenario import Scenario, ScenarioError, builtin_names, load_scenario

__version__ = "0.1.0"

__all__ = [
    "Cone",
    "Cylinder",
    "Method",
    "Params",
    "PlanResult",
    "Planner",
    "Scenario",
    "ScenarioError",
    "builtin_names",
    "clearance",
    "field",
    "field_terms",
    "load_result",
    "load_scenario",
    "paper_distance",
    "plan",
    "save_result",
]

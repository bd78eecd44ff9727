"""skyform: collision-free 3D paths for formation drone light shows.

The paper's artificial potential field planner (traditional and improved) with leader-follower
formation control. See ``docs/method.md`` for every equation and where it lives.
"""

from .export import write_csv_zip, write_skyc
from .field import field, field_terms
from .obstacles import Cone, Cylinder, Prism, clearance, clearance_normal, paper_distance
from .params import Method, Params
from .planner import ForceParts, Planner, PlanResult, plan
from .records import Event, EventType
from .results import load_result, save_result
from .safety import SafetyLimits, SafetyReport, check_show
from .scenario import Scenario, ScenarioError, builtin_names, load_scenario
from .timing import TimedShow, time_result

__version__ = "0.1.0"

__all__ = [
    "Cone",
    "Cylinder",
    "Event",
    "EventType",
    "ForceParts",
    "Method",
    "Params",
    "PlanResult",
    "Planner",
    "Prism",
    "SafetyLimits",
    "SafetyReport",
    "Scenario",
    "ScenarioError",
    "TimedShow",
    "builtin_names",
    "check_show",
    "clearance",
    "clearance_normal",
    "field",
    "field_terms",
    "load_result",
    "load_scenario",
    "paper_distance",
    "plan",
    "save_result",
    "time_result",
    "write_csv_zip",
    "write_skyc",
]

"""skyform: collision-free 3D paths for formation drone light shows.

The paper's artificial potential field planner (traditional and improved) with leader-follower
formation control, a safety layer that keeps distances in continuous time, flight timing under
speed and acceleration limits, whole shows from one storyboard file, and Skybrush export.

The way through, for a user::

    scenario = load_scenario("seed-triangle")   # a file or a built-in name
    result = plan(scenario)                     # PlanResult
    flight = fly(result)                        # time -> check: Flight(show=TimedShow, report)
    export(result_folder, "skyc", "show.skyc")  # load -> time -> check -> write

See ``docs/method.md`` for every equation and ``docs/architecture.md`` for the stages.
"""

from skyform.apf.field import field, field_terms
from skyform.apf.planner import ForceParts, Planner, plan
from skyform.apf.result import Event, EventType, PlanResult
from skyform.core.params import Method, Params
from skyform.core.timed import Lights, TimedShow
from skyform.geometry.obstacles import (
    Cone,
    Cylinder,
    Prism,
    clearance,
    clearance_normal,
    paper_distance,
)
from skyform.io.export import write_csv_zip, write_skyc
from skyform.io.results import load_result, save_result
from skyform.pipeline import (
    Flight,
    PipelineError,
    ReplanError,
    TimingOptions,
    export,
    fly,
    replan,
    rth,
    time_plan,
)
from skyform.safety.check import SafetyReport, check_show
from skyform.scenario.errors import ScenarioError
from skyform.scenario.load import builtin_names, load_scenario
from skyform.scenario.model import Limits, Scenario
from skyform.show import Show, load_show, plan_show

__version__ = "0.1.0"

__all__ = [
    "Cone",
    "Cylinder",
    "Event",
    "EventType",
    "Flight",
    "ForceParts",
    "Lights",
    "Limits",
    "Method",
    "Params",
    "PipelineError",
    "PlanResult",
    "Planner",
    "Prism",
    "ReplanError",
    "SafetyReport",
    "Scenario",
    "ScenarioError",
    "Show",
    "TimedShow",
    "TimingOptions",
    "builtin_names",
    "check_show",
    "clearance",
    "clearance_normal",
    "export",
    "field",
    "field_terms",
    "fly",
    "load_result",
    "load_scenario",
    "load_show",
    "paper_distance",
    "plan",
    "plan_show",
    "replan",
    "rth",
    "save_result",
    "time_plan",
    "write_csv_zip",
    "write_skyc",
]

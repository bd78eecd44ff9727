"""Shows: a storyboard of formations from one file.

:func:`load_show` reads a show file (recognised by its ``scenes`` key), :func:`plan_show` plans
takeoff, every transition and landing into one PlanResult (``result.scenes`` set), and
:func:`time_show` times it with its lights. See the README ("Shows") and docs/method.md.
"""

from skyform.show.assign import assign
from skyform.show.model import Show, ShowSpec, is_show_data, load_show, show_from_data
from skyform.show.plan import plan_show
from skyform.show.timed import colors_at, scene_worst, time_show

__all__ = [
    "Show",
    "ShowSpec",
    "assign",
    "colors_at",
    "is_show_data",
    "load_show",
    "plan_show",
    "scene_worst",
    "show_from_data",
    "time_show",
]

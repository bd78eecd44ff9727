"""Pictures, animation and the interactive viewer: the ``viz`` extra (matplotlib, plotly, pillow).

Nothing in the math layers imports this package; matplotlib and plotly are imported inside the
functions that need them, and a missing one raises :class:`VizDependencyError` (one line naming
the ``viz`` extra).
"""

from skyform.viz.animate import animate_result
from skyform.viz.common import VizDependencyError
from skyform.viz.plots import plot_result
from skyform.viz.viewer import write_viewer

__all__ = ["VizDependencyError", "animate_result", "plot_result", "write_viewer"]

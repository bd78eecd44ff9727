"""The artificial potential field planner: the paper's equations, the local-minimum escapes,
the compiled loop, the planner and its result, and a plan's metrics."""

"""Safety: the layer inside the planning loop, the plan's verdict, and the check of a timed show."""

"""When something goes wrong during a show: the return-to-home plan (and re-planning)."""

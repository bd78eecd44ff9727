"""Geometry: the solids (their distances and clearances), drone neighbours on a cell grid, and
straight legs flown together."""

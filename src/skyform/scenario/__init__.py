"""Scenario files: their models and checks, loading, the built-in scenarios."""

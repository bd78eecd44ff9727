"""The ``skyform`` command line: one library call per command, and everything that prints."""

from skyform.cli.app import main

__all__ = ["main"]

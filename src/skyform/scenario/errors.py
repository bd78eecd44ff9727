"""Errors a user can act on: one line, the file, the field, what is wrong."""

from __future__ import annotations

_CONTROL = {c: f"\\x{c:02x}" for c in (*range(32), 127)}


def one_line(text: str) -> str:
    """``text`` with every control character (newline, ESC, ...) escaped: one line, and
    nothing that a terminal would act on."""
    return text.translate(_CONTROL)


class ScenarioError(Exception):
    """A scenario that cannot be planned. ``str()`` is one line: file: field: reason."""

    def __init__(self, reason: str, field: str = "", source: str | None = None):
        self.reason, self.field, self.source = reason, field, source
        super().__init__(self.line())

    def line(self) -> str:
        parts = [p for p in (self.source, self.field) if p]
        return one_line(": ".join([*parts, self.reason]))

    def at(self, source: str) -> ScenarioError:
        return ScenarioError(self.reason, self.field, source)

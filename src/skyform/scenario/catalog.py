"""The built-in scenarios listed with their one-line summaries (``skyform scenarios``)."""

from __future__ import annotations

import yaml

from skyform.scenario.load import builtin_names, builtin_text


def top_level_description(text: str) -> str:
    """The top-level ``description`` of a scenario file, read from the parser's event stream
    (nothing is constructed), stopping there: a 10,000-drone file need not be parsed whole."""
    depth, is_key, want = 0, False, False
    for ev in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(ev, yaml.ScalarEvent) and depth == 1:
            if want:
                return ev.value
            if is_key and ev.value == "description":
                want = True
            is_key = not is_key
        elif isinstance(ev, yaml.CollectionStartEvent):
            if want:
                return ""
            if depth == 1:
                is_key = True  # the collection is a value; a key comes next
            depth += 1
        elif isinstance(ev, yaml.CollectionEndEvent):
            depth -= 1
            if depth == 0:
                break
        if depth == 1 and isinstance(ev, yaml.MappingStartEvent):
            is_key = True
    return ""


def builtin_summaries() -> list[tuple[str, str]]:
    """(name, first sentence of its description) of every built-in scenario."""
    out = []
    for name in builtin_names():
        desc = top_level_description(builtin_text(name))
        out.append((name, " ".join(desc.split()).split(": ")[0].split(". ")[0]))
    return out

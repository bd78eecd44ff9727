"""Reading scenario files (YAML/TOML/JSON) and the built-in ones; pydantic errors as one line."""

from __future__ import annotations

import json
import math
import re
import reprlib
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from pydantic import (
    BaseModel,
    ValidationError,
)

from skyform.scenario.errors import ScenarioError
from skyform.scenario.model import (
    COLOR_PATTERN,
    MAX_DRONES,
    MAX_FILE_BYTES,
    NAME_PATTERN,
    ObstacleSpec,
    Scenario,
)

# --- loading ---------------------------------------------------------------------------------


def builtin_names() -> list[str]:
    files = resources.files("skyform.scenario") / "builtin"
    return sorted(p.name[: -len(".yaml")] for p in files.iterdir() if p.name.endswith(".yaml"))


def builtin_text(name: str) -> str:
    return (resources.files("skyform.scenario") / "builtin" / f"{name}.yaml").read_text("utf-8")


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            # a key from the file may hold anything (a newline, a terminal escape): quote it
            text = str(part)
            if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,63}", text):
                text = _shorten.repr(text)
            out += ("." if out else "") + text
    return out


def _model_at(loc: tuple) -> type[BaseModel] | None:
    """The model class a location points into (for listing allowed keys)."""
    model: Any = Scenario
    for part in loc:
        if isinstance(part, int):
            continue
        field = getattr(model, "model_fields", {}).get(part)
        if field is None:
            return None
        ann = field.annotation
        for cand in (ann, *getattr(ann, "__args__", ())):
            for inner in (cand, *getattr(cand, "__args__", ())):
                if isinstance(inner, type) and issubclass(inner, BaseModel):
                    model = inner
                    break
            else:
                continue
            break
        else:
            return None
    return model


_VEC_FIELDS = ("start", "goal")
_shorten = reprlib.Repr()
_shorten.maxstring = _shorten.maxother = 40
_shorten.maxlist = _shorten.maxtuple = 4
_shorten.maxdict, _shorten.maxlevel = 3, 2


def _shown(value: Any) -> str:
    """A short, safe rendering of an input value: bounded in length whatever its size (a YAML
    alias bomb holds billions of references), ``true``/``false``/``null`` as YAML writes them."""
    if value is None or isinstance(value, bool):
        return {None: "null", True: "true", False: "false"}[value]
    return _shorten.repr(value)


def _kind(value: Any) -> str:
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list | tuple):
        return f"a list of {len(value)}"
    if isinstance(value, str):
        return f"the text {_shorten.repr(value)}"
    return _shown(value)


def format_validation_error(err: ValidationError) -> tuple[str, str]:
    """(field, reason) of the first error, in words a user can act on."""
    e = err.errors(include_url=False)[0]
    loc = tuple(e.get("loc", ()))
    # Tagged unions put the member's name into the location; drop it.
    loc = tuple(p for p in loc if p not in ("tuple[float, float, float]",))
    typ, msg = e.get("type", ""), e.get("msg", "invalid")
    ctx = e.get("ctx") or {}
    inp = e.get("input")
    # [x, y, z] vectors: report the vector, not pydantic's tuple item ("start[2]: missing")
    names = [p for p in loc if isinstance(p, str)]
    if names and names[-1] in _VEC_FIELDS:
        at = max(i for i, p in enumerate(loc) if p == names[-1])
        tail = loc[at + 1 :]
        if (typ in ("too_long", "too_short", "tuple_type") and not tail) or (
            typ == "missing" and len(tail) == 1
        ):
            return _loc(loc[: at + 1]), (
                f"must be a list of three numbers [x, y, z] (metres), got {_kind(inp)}"
            )
    field = _loc(loc)
    if typ == "extra_forbidden":
        model = _model_at(loc[:-1])
        allowed = ", ".join(model.model_fields) if model else ""
        reason = f"unknown key {loc[-1]!r}" + (f" (allowed: {allowed})" if allowed else "")
        if model is ObstacleSpec and loc[-1] in ("z", "base", "bottom", "z_base"):
            reason += "; obstacles stand on the ground (z = 0) and have no base height"
        return field, reason
    if typ == "missing":
        return field, "required key is missing"
    if typ == "obstacle_shape":
        return field, msg
    if typ == "finite_number" or (isinstance(inp, float) and not math.isfinite(inp)):
        return field, f"must be a finite number, got {_shown(inp)}"
    if typ == "too_long" and ctx.get("field_type") == "List":
        what = {"drones": "drones", "followers": "followers", "obstacles": "obstacles"}.get(
            str(loc[-1]) if loc else "", "items"
        )
        n, limit = ctx.get("actual_length"), ctx.get("max_length")
        extra = f" (with its leader, {MAX_DRONES} drones)" if what == "followers" else ""
        return field, f"{n} {what} is more than the limit of {limit}{extra}"
    if typ == "string_pattern_mismatch" and ctx.get("pattern") == NAME_PATTERN:
        return field, (
            "a name must be 1 to 64 letters, digits, '_', '.' or '-', starting with a letter "
            f"or a digit (no '/', no spaces), got {_shown(inp)}"
        )
    if typ == "string_pattern_mismatch" and ctx.get("pattern") == COLOR_PATTERN:
        return field, f"a colour must be #rrggbb (six hex digits), got {_shown(inp)}"
    if typ in ("model_type", "dict_type"):
        return field, f"must be a mapping of keys (key: value), got {_kind(inp)}"
    if typ in ("list_type", "tuple_type"):
        return field, f"must be a list, got {_kind(inp)}"
    if typ == "int_from_float":
        return field, f"must be a whole number, got {_shown(inp)}"
    reason = msg[0].lower() + msg[1:]
    for old, new in (("input should be", "must be"), ("string should", "must")):
        if reason.startswith(old):
            reason = new + reason[len(old) :]
    reason += f", got {_kind(inp) if isinstance(inp, dict | list | tuple) else _shown(inp)}"
    return field, reason


_YamlBase = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's parser when present


class _DuplicateKey(Exception):
    pass


class _StrictLoader(_YamlBase):  # type: ignore[misc, valid-type]
    """yaml's safe loader (no tags that build Python objects) that refuses a key given twice in
    one mapping: YAML would silently keep the last one, so a hand edit could be ignored."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.get(key)
                except TypeError:
                    continue  # unhashable: the base class reports it
                if first is not None:
                    raise yaml.constructor.ConstructorError(
                        None,
                        None,
                        f"key {key!r} given twice (first on line {first + 1})",
                        key_node.start_mark,
                    )
                seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep)


def _json_pairs(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


def parse_text(text: str, suffix: str, source: str) -> Any:
    try:
        if suffix in (".yaml", ".yml"):
            return yaml.load(text, Loader=_StrictLoader)  # a safe loader, see above
        if suffix == ".toml":
            return tomllib.loads(text)
        if suffix == ".json":
            return json.loads(text, object_pairs_hook=_json_pairs)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        context = getattr(e, "context", None) or ""
        if context.startswith("expected"):  # "expected a single document ... but found another"
            problem = f"{context} {problem}"
        raise ScenarioError(f"{where}not valid YAML ({problem})", source=source) from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"not valid TOML ({e})", source=source) from None
    except json.JSONDecodeError as e:
        raise ScenarioError(f"line {e.lineno}: not valid JSON ({e.msg})", source=source) from None
    except _DuplicateKey as e:
        raise ScenarioError(
            f"not valid JSON (key {e.args[0]!r} given twice)", source=source
        ) from None
    except RecursionError:
        raise ScenarioError(
            "nested too deeply to be a scenario (lists or mappings inside each other)",
            source=source,
        ) from None
    raise ScenarioError(
        f"unknown file type {suffix!r} (allowed: .yaml, .yml, .toml, .json)", source=source
    )


def require_mapping(data: Any, source: str) -> dict:
    """The parsed top level of a scenario or show file, which must be a mapping; else one
    ScenarioError line naming the file."""
    if data is None:
        raise ScenarioError("file is empty", source=source)
    if not isinstance(data, dict):
        raise ScenarioError(
            f"top level must be a mapping of keys, got {type(data).__name__}", source=source
        )
    return data


def scenario_from_data(data: Any, source: str = "<scenario>") -> Scenario:
    """Validate parsed data into a Scenario, raising ScenarioError with a one-line message."""
    require_mapping(data, source)
    try:
        return Scenario.model_validate(data)
    except ScenarioError as e:
        raise e.at(source) from None
    except ValidationError as e:
        field, reason = format_validation_error(e)
        raise ScenarioError(reason, field, source) from None


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario from a file (.yaml, .yml, .toml, .json) or a built-in name.

    Raises
    ------
    ScenarioError
        With a one-line message naming the file, the field and the reason.
    """
    text, suffix, source = read_scenario_text(name_or_path)
    return scenario_from_data(parse_text(text, suffix, source), source)


def read_scenario_text(name_or_path: str | Path) -> tuple[str, str, str]:
    """The text, file type and display name of a scenario file or built-in."""
    s = str(name_or_path)
    path = Path(s)
    if path.is_file():
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ScenarioError(f"file is larger than {MAX_FILE_BYTES // 2**20} MiB", source=s)
        try:
            raw = path.read_bytes()
        except OSError as e:
            raise ScenarioError(f"cannot be read ({e.strerror or e})", source=s) from None
        if b"\x00" in raw:
            raise ScenarioError("not a text file (contains NUL bytes)", source=s)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise ScenarioError(f"not UTF-8 text (byte {e.start})", source=s) from None
        return text, path.suffix.lower(), s
    if path.exists():
        raise ScenarioError("not a regular file", source=s)
    names = builtin_names()
    if s in names:
        return builtin_text(s), ".yaml", f"<built-in {s}>"
    if re.search(r"[/\\.]", s):
        raise ScenarioError("no such file", source=s)
    raise ScenarioError(f"unknown built-in scenario (known: {', '.join(names)})", source=s)

"""Load scenario YAML files into :class:`Scenario`, with one-line errors.

A file may name ``base: other.yaml`` (relative to itself): the base is loaded
first (recursively) and the file's own keys are deep-merged over it (mappings
merge key by key, lists and scalars replace, ``null`` replaces too). So a CI
campaign can shrink ``scenarios/turn.yaml`` by overriding a few keys.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import os
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from .base import FastSafeLoader, LocatedError, format_loc
from .models import Scenario

__all__ = [
    "ScenarioError",
    "canonical_json",
    "deep_merge",
    "export_json_schema",
    "load_scenario",
    "load_scenario_data",
    "parse_scenario",
    "scenario_hash",
]

#: the key naming a base file; only at the top level
BASE_KEY = "base"
#: keys that select a member of a tagged union
UNION_TAGS = ("kind", "plan")


class ScenarioError(ValueError):
    """An invalid scenario; ``str()`` is one line ``FILE: field.path: message``.

    Attributes
    ----------
    source : str
        The file (or ``<scenario>`` for in-memory data).
    loc : str
        The field path (``maneuvers[2].bank_deg``), a YAML position
        (``line 3, column 5``) or ``""`` for file-level problems.
    message : str
        What is wrong.
    """

    def __init__(self, source: str, loc: str, message: str) -> None:
        self.source = str(source)
        self.loc = loc
        self.message = " ".join(str(message).split())  # always one line
        text = f"{self.source}: {loc}: {self.message}" if loc else f"{self.source}: {self.message}"
        super().__init__(text)


# --------------------------------------------------------------------------- YAML


class _StrictLoader(FastSafeLoader):  # type: ignore[misc,valid-type]
    """SafeLoader that refuses duplicate mapping keys (PyYAML keeps the last silently)."""


def _construct_mapping(loader: _StrictLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    loader.flatten_mapping(node)
    out: dict[Any, Any] = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            duplicate = key in out
        except TypeError as exc:  # unhashable key such as a list
            raise yaml.constructor.ConstructorError(
                None, None, "unhashable mapping key", key_node.start_mark
            ) from exc
        if duplicate:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        out[key] = loader.construct_object(value_node, deep=deep)
    return out


_StrictLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
    _construct_mapping,  # type: ignore[arg-type]
)


def _display(path: Path) -> str:
    return os.path.normpath(str(path))


def _read_yaml(path: Path, shown: str, referrer: str | None) -> dict[str, Any]:
    """Parse one file into a mapping.

    ``shown`` names the file in messages; ``referrer`` is the file whose
    ``base`` key names it (a missing base is that file's error), or None.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        if referrer is not None:
            raise ScenarioError(referrer, BASE_KEY, f"file not found: {shown}") from None
        raise ScenarioError(shown, "", "file not found") from None
    except IsADirectoryError:
        if referrer is not None:
            raise ScenarioError(referrer, BASE_KEY, f"is a directory: {shown}") from None
        raise ScenarioError(shown, "", "is a directory, not a scenario file") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(shown, "", f"not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise ScenarioError(shown, "", f"cannot read: {exc.strerror}") from None
    try:
        data = yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        problem = exc.problem or exc.context or "invalid YAML"
        position = f"line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ScenarioError(shown, position, f"YAML syntax error: {problem}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(shown, "", f"YAML error: {exc}") from None
    if data is None:
        raise ScenarioError(shown, "", "empty scenario file")
    if not isinstance(data, dict):
        raise ScenarioError(shown, "", f"top level must be a mapping, got {_kind(data)}")
    return data


def _kind(value: Any) -> str:
    return {list: "a list", str: "a string"}.get(type(value), type(value).__name__)


def deep_merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Merge ``override`` over ``base``: mappings merge recursively, anything else replaces.

    A mapping that names another ``kind`` or ``plan`` than the base's (another
    residual type, sampling plan, ...) replaces it instead of merging, so the old
    type's keys do not leak into the new one.

    Parameters
    ----------
    base, override : mapping
        Parsed YAML; neither is modified.

    Returns
    -------
    dict
        A new mapping.
    """
    out = dict(base)
    for key, value in override.items():
        old = out.get(key)
        if isinstance(value, Mapping) and isinstance(old, Mapping) and not _retyped(old, value):
            out[key] = deep_merge(old, value)
        else:
            out[key] = value
    return out


def _retyped(base: Mapping[str, Any], override: Mapping[str, Any]) -> bool:
    """Whether ``override`` selects another union member (``kind``/``plan``) than ``base``."""
    return any(tag in override and override[tag] != base.get(tag) for tag in UNION_TAGS)


def load_scenario_data(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The merged raw mapping of a scenario file (``base`` chain resolved, not validated).

    Raises
    ------
    ScenarioError
        Missing or unreadable file, YAML error, bad or circular ``base``.
    """
    return _load_chain(Path(path), str(path), None, ())


def _load_chain(
    path: Path, shown: str, referrer: str | None, chain: tuple[str, ...]
) -> dict[str, Any]:
    data = _read_yaml(path, shown, referrer)
    if BASE_KEY not in data:
        return data
    base = data.pop(BASE_KEY)
    if not isinstance(base, str) or not base.strip():
        raise ScenarioError(shown, BASE_KEY, "must be a file path (relative to this file)")
    base_path = path.parent / base
    me = os.path.realpath(path)
    if os.path.realpath(base_path) in (*chain, me):
        raise ScenarioError(shown, BASE_KEY, f"circular base chain through {_display(base_path)}")
    parent = _load_chain(base_path, _display(base_path), shown, (*chain, me))
    return deep_merge(parent, data)


# --------------------------------------------------------------------------- validation


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Load and validate a scenario file.

    Parameters
    ----------
    path : str or path-like
        The YAML file. Errors name it as given.

    Returns
    -------
    Scenario
        The validated, frozen scenario.

    Raises
    ------
    ScenarioError
        For any problem: missing file, YAML syntax, unknown key, wrong type,
        out-of-range value, unknown name, duplicate id, missing base file.
    """
    return parse_scenario(load_scenario_data(path), source=str(path))


def parse_scenario(data: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate an already parsed mapping (no ``base`` handling).

    Parameters
    ----------
    data : mapping
        Raw scenario data.
    source : str
        Name used in error messages.

    Raises
    ------
    ScenarioError
        One line ``source: field.path: message``.
    """
    if not isinstance(data, Mapping):
        raise ScenarioError(source, "", f"top level must be a mapping, got {_kind(data)}")
    bad_keys = [k for k in data if not isinstance(k, str)]
    if bad_keys:
        raise ScenarioError(source, str(bad_keys[0]), "keys must be strings")
    try:
        return Scenario.model_validate(dict(data))
    except ValidationError as exc:
        loc, message = _describe(exc, data)
        raise ScenarioError(source, loc, message) from None
    except LocatedError as exc:  # pragma: no cover - pydantic wraps these
        raise ScenarioError(source, format_loc(exc.loc), exc.message) from None


def _describe(exc: ValidationError, data: Mapping[str, Any]) -> tuple[str, str]:
    """The first error (errors of one field merged) as ``(field path, message)``."""
    errors = [(err["type"], *_one(err, data)) for err in exc.errors()]
    groups: dict[str, list[str]] = {}
    for kind, loc, message in errors:
        if kind == "too_short" and any(
            len(other) > len(loc) and other[: len(loc)] == loc for _, other, _ in errors
        ):
            continue  # a list whose only item failed is "too short" as a consequence
        key = format_loc(loc)
        if message not in groups.setdefault(key, []):
            groups[key].append(message)
    first = next(iter(groups))
    message = " or ".join(groups[first])
    if len(groups) > 1:
        n = len(groups) - 1
        message += f" (and {n} more error{'s' if n > 1 else ''})"
    return first, message


def _one(err: Mapping[str, Any], data: Mapping[str, Any]) -> tuple[tuple[str | int, ...], str]:
    kind = err["type"]
    ctx = err.get("ctx") or {}
    loc = _clean_loc(err["loc"], data, kind)
    message = str(err["msg"])
    if kind == "value_error":
        cause = ctx.get("error")
        if isinstance(cause, LocatedError):
            return (*loc, *cause.loc), cause.message
        message = message.removeprefix("Value error, ")
    elif kind == "assertion_error":
        message = message.removeprefix("Assertion failed, ")
    elif kind == "extra_forbidden":
        message = _unknown_key(loc, data)
    elif kind == "union_tag_invalid":
        disc = str(ctx.get("discriminator", "")).strip("'")
        loc = (*loc, disc)
        message = f"unknown {disc} {ctx.get('tag')!r}; expected one of {ctx.get('expected_tags')}"
    elif kind == "union_tag_not_found":
        disc = str(ctx.get("discriminator", "")).strip("'")
        loc = (*loc, disc)
        message = f"missing key {disc!r} (it selects the type)"
    elif kind == "literal_error":
        message = f"unknown value {err.get('input')!r}; expected {ctx.get('expected')}"
    elif kind == "missing":
        message = "required key is missing"
    elif kind == "string_pattern_mismatch":
        message = (
            f"{err.get('input')!r} is not an identifier (letters, digits and _, "
            "not starting with a digit)"
        )
    elif kind == "tuple_type":
        message = "Input should be a list"
    return loc, message


def _clean_loc(loc: tuple[str | int, ...], data: Any, kind: str) -> tuple[str | int, ...]:
    """Drop pydantic's union labels (``turn``, ``float``, ``[key]``) from an error loc.

    Walks the raw input alongside the loc: a string part that is not a key of
    the current mapping is a union member label, unless it is the missing key
    of a ``missing`` error.
    """
    out: list[str | int] = []
    cur: Any = data
    for i, part in enumerate(loc):
        last = i == len(loc) - 1
        if isinstance(cur, Mapping) and part in cur:
            out.append(str(part))  # a mapping key, even if YAML made it an int
            cur = cur[part]
        elif isinstance(part, int) and isinstance(cur, list | tuple):
            out.append(part)
            cur = cur[part] if 0 <= part < len(cur) else None
        elif last and kind == "missing":
            out.append(part)
        # else: a union label (discriminator tag, 'float', 'tuple[...]', '[key]'): skip
    return tuple(out)


def _unknown_key(loc: tuple[str | int, ...], data: Any) -> str:
    key = loc[-1] if loc else "?"
    allowed = _allowed_keys(loc[:-1], data)
    if not allowed:
        return f"unknown key {key!r}"
    close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
    if close:
        return f"unknown key {key!r} (did you mean {close[0]!r}?)"
    return f"unknown key {key!r}; allowed: {', '.join(allowed)}"


def _allowed_keys(loc: tuple[str | int, ...], data: Any) -> list[str]:
    """The field names of the model found at ``loc`` (empty if it cannot be resolved)."""
    tp: Any = Scenario
    cur: Any = data
    for part in loc:
        tp = _resolve(tp, cur)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            field = tp.model_fields.get(str(part))
            if field is None:
                return []
            tp = field.annotation
        elif typing.get_origin(tp) is tuple:
            args = typing.get_args(tp)
            tp = (
                args[0]
                if len(args) == 2 and args[1] is Ellipsis
                else args[min(int(part), len(args) - 1)]
            )
        elif typing.get_origin(tp) is dict:
            tp = typing.get_args(tp)[1]
        else:
            return []
        try:
            cur = cur[part]
        except (KeyError, IndexError, TypeError):
            cur = None
    tp = _resolve(tp, cur)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        names = list(tp.model_fields)
        return names + [BASE_KEY] if tp is Scenario else names
    return []


def _resolve(tp: Any, value: Any) -> Any:
    """Unwrap Annotated / Optional / tagged unions to the member matching ``value``."""
    for _ in range(10):
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            tp = typing.get_args(tp)[0]
        elif origin is typing.Union or origin is types.UnionType:
            members = [a for a in typing.get_args(tp) if a is not type(None)]
            models = [m for m in members if isinstance(m, type) and issubclass(m, BaseModel)]
            if len(members) == 1:
                tp = members[0]
            elif models and isinstance(value, Mapping):
                for m in models:
                    for disc in ("kind", "plan"):
                        field = m.model_fields.get(disc)
                        if field is not None and field.default == value.get(disc):
                            return m
                return None
            else:
                return None
        else:
            return tp
    return tp


# --------------------------------------------------------------------------- hash / schema


def canonical_json(scenario: Scenario) -> str:
    """The validated scenario as canonical JSON (sorted keys, no spaces, defaults filled)."""
    return json.dumps(
        scenario.model_dump(mode="json"),
        sort_keys=True,
        separators=(",", ":"),
        ensure_ascii=False,
        allow_nan=False,
    )


def scenario_hash(scenario: Scenario) -> str:
    """sha256 hex digest of :func:`canonical_json`.

    Any change of a validated value (including one left to its default that
    changes when the default changes) gives a new hash; YAML key order,
    comments, ``base`` splitting and ``30`` vs ``30.0`` do not.
    """
    return hashlib.sha256(canonical_json(scenario).encode("utf-8")).hexdigest()


#: pydantic's constraint names (left in the schema where a constraint sits on an
#: annotated type with a validator) -> the standard JSON Schema keywords
_STANDARD_BOUNDS = {
    "ge": "minimum",
    "le": "maximum",
    "gt": "exclusiveMinimum",
    "lt": "exclusiveMaximum",
}
#: keywords whose value maps names to schemas (their keys are names, not keywords)
_NAME_MAPS = ("properties", "$defs", "patternProperties", "dependentSchemas")
#: name of the overlay variant of a definition
_OVERLAY = "{}Overlay"


def _standard_bounds(node: Any) -> Any:
    """A copy of a schema with pydantic's ``ge``/``le``/``gt``/``lt`` as standard keywords."""
    if isinstance(node, list):
        return [_standard_bounds(v) for v in node]
    if not isinstance(node, dict):
        return node
    out: dict[str, Any] = {}
    for key, value in node.items():
        if key in _NAME_MAPS and isinstance(value, dict):
            out[key] = {name: _standard_bounds(v) for name, v in value.items()}
        elif key in _STANDARD_BOUNDS and isinstance(value, int | float):
            std = _STANDARD_BOUNDS[key]
            # both given: the tighter bound wins
            tighter = max if std in ("minimum", "exclusiveMinimum") else min
            out[std] = tighter(value, out[std]) if std in out else value
        elif key == "discriminator":
            continue  # OpenAPI, not JSON Schema: editors flag it as an unknown keyword
        else:
            out[key] = _standard_bounds(value)
    return out


def _overlay(node: Any, todo: list[str]) -> Any:
    """The overlay variant of a schema reached through mappings only from the top.

    A file with ``base`` deep-merges its mappings over the base's, so there a key
    may be left out (no ``required``) and a union member may be given in part
    (``oneOf`` becomes ``anyOf``); lists replace the base's, so their items are
    complete and keep the full schema. Definitions referenced here get an overlay
    variant (``<Name>Overlay``), whose names are appended to ``todo``.
    """
    if not isinstance(node, dict):
        return node
    out: dict[str, Any] = {}
    for key, value in node.items():
        if key == "$ref" and isinstance(value, str) and value.startswith("#/$defs/"):
            name = value.rsplit("/", 1)[1]
            todo.append(name)
            out[key] = f"#/$defs/{_OVERLAY.format(name)}"
        elif key == "required":
            continue
        elif key in ("properties", "patternProperties") and isinstance(value, dict):
            out[key] = {k: _overlay(v, todo) for k, v in value.items()}
        elif key == "additionalProperties" and isinstance(value, dict):
            out[key] = _overlay(value, todo)
        elif key in ("oneOf", "anyOf") and isinstance(value, list):
            out["anyOf"] = [_overlay(v, todo) for v in value]
        elif key == "allOf" and isinstance(value, list):
            out[key] = [_overlay(v, todo) for v in value]
        else:  # items, prefixItems, bounds, types, descriptions: as they are
            out[key] = value
    return out


def apply_axis_limits(
    schema: dict[str, Any], limits: Mapping[str, tuple[float, float]]
) -> dict[str, Any]:
    """Set the envelope axes' ``minimum``/``maximum`` of a schema to an aircraft's limits.

    The hook for per-aircraft physical limits (``aircraft/<name>/``): ``limits`` maps
    an axis of :data:`~fddflight.scenario.models.ENVELOPE_AXES` to ``(lo, hi)``; the
    bounds of that axis in ``EnvelopePoint`` (the reference point) and in
    ``Envelope`` (both ends of each range) are replaced. Modifies ``schema`` in
    place (as :func:`export_json_schema` returns it) and returns it.
    """
    defs = schema["$defs"]
    for axis, (lo, hi) in limits.items():
        bound = {"minimum": float(lo), "maximum": float(hi)}
        targets = [defs["EnvelopePoint"]["properties"][axis]]
        targets += defs["Envelope"]["properties"][axis]["prefixItems"]
        for target in targets:
            for key in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
                target.pop(key, None)
            target.update(bound)
    return schema


def export_json_schema(
    limits: Mapping[str, tuple[float, float]] | None = None,
    *,
    aircraft: str | None = None,
) -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of a scenario file, for editors.

    Standard keywords only (``minimum``, ``exclusiveMaximum``, ...), so an editor
    flags an out-of-range value. A file without ``base`` must be a complete
    scenario (``$defs/Scenario``); a file with ``base`` is an overlay
    (``$defs/ScenarioOverlay``): every key may be left to the base, but what it
    gives is checked (types, bounds, unknown keys; list items in full, since
    lists replace the base's).

    Parameters
    ----------
    limits : mapping, optional
        Physical limits ``{axis: (lo, hi)}`` for the envelope axes (see
        :func:`apply_axis_limits`); default: those of ``aircraft``.
    aircraft : str, optional
        An aircraft folder whose ``limits.yaml`` bounds the envelope; default the
        widest limits of every known aircraft (a schema for any of them).
    """
    from .aircraft import load_limits, widest_limits
    from .base import ENVELOPE_AXES

    if limits is None:
        if aircraft is not None:
            lim = load_limits(aircraft)
            limits = {ax: getattr(lim, ax) for ax in ENVELOPE_AXES}
        else:
            limits = widest_limits()
    raw = _standard_bounds(Scenario.model_json_schema(mode="validation"))
    defs: dict[str, Any] = raw.pop("$defs", {})
    full = {k: v for k, v in raw.items() if k != "$schema"}
    full["title"] = "fddflight scenario"
    defs["Scenario"] = full
    apply_axis_limits({"$defs": defs}, limits)  # before the overlays copy the bounds
    todo: list[str] = []
    overlay = _overlay(full, todo)
    overlay["title"] = "fddflight scenario overlay (a file with base)"
    overlay["properties"] = {
        BASE_KEY: {
            "type": "string",
            "description": "file (relative to this one) whose keys this file deep-merges over",
        },
        **overlay["properties"],
    }
    overlay["required"] = [BASE_KEY]
    defs["ScenarioOverlay"] = overlay
    done: set[str] = set()
    while todo:
        name = todo.pop()
        if name in done:
            continue
        done.add(name)
        defs[_OVERLAY.format(name)] = _overlay(defs[name], todo)
    schema: dict[str, Any] = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "fddflight scenario",
        "description": "A scenario file (scenarios/*.yaml), or with base: an overlay "
        "merged over another (campaigns/*.yaml).",
        "type": "object",
        "if": {"required": [BASE_KEY]},
        "then": {"$ref": "#/$defs/ScenarioOverlay"},
        "else": {"$ref": "#/$defs/Scenario"},
        "$defs": defs,
    }
    return schema

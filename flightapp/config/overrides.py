"""`--set PATH=VALUE` overrides, applied to the raw document before validation.

PATH: dot-separated field names with list indices, e.g. `bar.mass`, `vehicles[0].mass`,
`plan.steps[2].goto.at`; a list of vehicles can also be indexed by id: `vehicles.astec.mass`.
VALUE: parsed as YAML (`2.0` a number, `known` a string, `null` unsets an optional field,
`[0, 0, 1]` a list). A path that names no field of the schema is an error naming it.
"""

from __future__ import annotations

import difflib
import re
import types
from dataclasses import dataclass
from typing import Annotated, Any, Union, get_args, get_origin

import yaml
from pydantic import BaseModel

from flightapp.config.errors import ConfigIssue

Segment = str | int
SET_FILE = "--set"

_PART = re.compile(r"^(?:(?P<name>[A-Za-z_][A-Za-z0-9_-]*)|(?P<num>\d+))(?P<idx>(?:\[\d+\])*)$")
_IDX = re.compile(r"\[(\d+)\]")


@dataclass(frozen=True, slots=True)
class Override:
    text: str  # as given, "vehicles.astec.mass=2.5"
    path: tuple[Segment, ...]  # ("vehicles", "astec", "mass")
    value: Any  # the parsed YAML value

    @property
    def path_text(self) -> str:
        return self.text.split("=", 1)[0].strip()


class OverrideError(Exception):
    def __init__(self, issue: ConfigIssue) -> None:
        self.issue = issue
        super().__init__(str(issue))


def format_loc(loc: tuple[Segment, ...]) -> str:
    """('vehicles', 1, 'mass') -> 'vehicles[1].mass'."""
    out = ""
    for seg in loc:
        if isinstance(seg, int):
            out += f"[{seg}]"
        else:
            out += f".{seg}" if out else seg
    return out


def parse_path(text: str) -> tuple[Segment, ...]:
    segs: list[Segment] = []
    for part in text.split("."):
        m = _PART.match(part)
        if m is None:
            raise ValueError(f"malformed path segment {part!r}")
        if m["name"] is not None:
            segs.append(m["name"])
        else:
            segs.append(int(m["num"]))
        segs.extend(int(i) for i in _IDX.findall(m["idx"]))
    return tuple(segs)


def parse_override(text: str) -> Override:
    """'PATH=VALUE' -> Override; raises OverrideError (file '--set') when malformed."""
    if "=" not in text:
        raise OverrideError(ConfigIssue(SET_FILE, text, "expected PATH=VALUE, e.g. bar.mass=2.0"))
    path_text, value_text = text.split("=", 1)
    path_text = path_text.strip()
    try:
        path = parse_path(path_text)
    except ValueError as e:
        raise OverrideError(
            ConfigIssue(SET_FILE, path_text, f"{e} (paths look like vehicles[0].mass)")
        ) from None
    try:
        value = yaml.safe_load(value_text)
    except yaml.YAMLError as e:
        msg = str(e).replace("\n", " ")
        raise OverrideError(
            ConfigIssue(SET_FILE, path_text, f"value {value_text!r} is not YAML: {msg}")
        ) from None
    return Override(text=text, path=path, value=value)


# ---------------------------------------------------------------------------- schema walking


class _NoChild(Exception):
    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


def unwrap_type(tp: Any) -> Any:
    while get_origin(tp) is Annotated:
        tp = get_args(tp)[0]
    if get_origin(tp) in (Union, types.UnionType):
        members = [a for a in get_args(tp) if a is not type(None)]
        structured = [m for m in members if _is_structured(unwrap_type(m))]
        if len(members) == 1 or len(structured) == 1:
            return unwrap_type(structured[0] if structured else members[0])
    return tp


def _is_structured(tp: Any) -> bool:
    return (isinstance(tp, type) and issubclass(tp, BaseModel)) or get_origin(tp) in (
        list,
        dict,
        tuple,
    )


def child_type(tp: Any, seg: Segment) -> Any:
    """The type of field/element `seg` of `tp` (a model, list, tuple or dict); _NoChild if none."""
    tp = unwrap_type(tp)
    origin = get_origin(tp)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        fields = tp.model_fields
        if isinstance(seg, int):
            raise _NoChild(f"is a mapping, not a list (no index [{seg}])")
        if seg in fields:
            return fields[seg].annotation
        near = difflib.get_close_matches(str(seg), list(fields), n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else f" (fields: {', '.join(fields)})"
        raise _NoChild(f"no field {seg!r}{hint}")
    if origin is list:
        return get_args(tp)[0]  # int index, or an element id (resolved on the document)
    if origin is tuple:
        args = get_args(tp)
        if isinstance(seg, int) and seg < len(args):
            return args[seg]
        raise _NoChild(f"index {seg!r} out of range (a {len(args)}-tuple)")
    if origin is dict:
        if isinstance(seg, str):
            return get_args(tp)[1]
        raise _NoChild(f"keys are names, not {seg!r}")
    raise _NoChild(f"a scalar has no field {seg!r}")


# --------------------------------------------------------------------------------- applying


def _fail(ov: Override, here: str, reason: str) -> OverrideError:
    text = f"unknown path: {here} has {reason}" if reason.startswith("no ") else f"{here}: {reason}"
    return OverrideError(ConfigIssue(SET_FILE, ov.path_text, text))


def apply_override(
    doc: dict[str, Any], ov: Override, schema: type[BaseModel]
) -> tuple[Segment, ...]:
    """Set ov.value at ov.path in doc (in place); returns the resolved location (ids -> indices).

    Raises OverrideError naming the path when it names no field of `schema` or cannot be followed.
    """
    node: Any = doc
    tp: Any = schema
    resolved: list[Segment] = []
    n = len(ov.path)
    for i, seg in enumerate(ov.path):
        here = format_loc(tuple(resolved)) or "the document"
        try:
            tp = child_type(tp, seg)
        except _NoChild as e:
            raise _fail(ov, here, e.reason) from None
        last = i == n - 1
        if isinstance(node, dict):
            if isinstance(seg, int):
                raise _fail(ov, here, f"is a mapping, not a list (no index [{seg}])")
            resolved.append(seg)
            if last:
                node[seg] = ov.value
            else:
                if node.get(seg) is None:
                    if isinstance(ov.path[i + 1], int):
                        raise _fail(
                            ov,
                            here,
                            f"{seg!r} is not set: give the whole list, e.g. {format_loc(tuple(resolved))}=[...]",
                        )
                    node[seg] = {}
                node = node[seg]
        elif isinstance(node, list):
            if isinstance(seg, str):
                ids = [e.get("id") for e in node if isinstance(e, dict)]
                if seg not in ids:
                    known = ", ".join(str(x) for x in ids if x is not None) or "none"
                    raise _fail(ov, here, f"no element with id {seg!r} (ids: {known})")
                idx = ids.index(seg)
            else:
                idx = seg
                if not 0 <= idx < len(node):
                    raise _fail(ov, here, f"index [{idx}] out of range ({len(node)} elements)")
            resolved.append(idx)
            if last:
                node[idx] = ov.value
            else:
                node = node[idx]
        else:
            raise _fail(ov, here, f"is a {type(node).__name__} value, it has no field {seg!r}")
    return tuple(resolved)

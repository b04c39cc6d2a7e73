"""Read a mission (or config) YAML file, resolve `config:`, apply `--set` overrides, validate, and
hand back a `Mission` that converts to the core dataclasses. All problems found are raised together
as one ConfigError.
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError
from pydantic_core import ErrorDetails

from flightapp.config.documents import FORMAT_VERSION, MISSION_ONLY_KEYS, SYSTEM_KEYS, MissionConfig
from flightapp.config.errors import ConfigError, ConfigIssue
from flightapp.config.fields import FieldIssues
from flightapp.config.overrides import (
    Override,
    OverrideError,
    Segment,
    apply_override,
    child_type,
    format_loc,
    parse_override,
    unwrap_type,
)
from flightapp.config.plan import Plan
from flightapp.core.params import (
    BaseGains,
    ControllerConfig,
    Saturations,
    SystemParams,
    VehicleGains,
)
from flightapp.core.thrust import ThrustModel
from flightapp.flight.plan import plan_trajectory
from flightapp.flight.trajectory import ReferenceTrajectory

_CONFIG_FILE_KEYS = ("format_version", "description", *SYSTEM_KEYS)


# ------------------------------------------------------------------------------------- YAML


_BaseLoader: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _UniqueKeyLoader(_BaseLoader):  # type: ignore[misc, valid-type]
    """Safe YAML loader that rejects duplicate keys (PyYAML silently keeps the last one)."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    loader.flatten_mapping(node)
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node)
        try:
            dup = key in seen
            seen.add(key)
        except TypeError:  # unhashable key: let the constructor complain
            continue
        if dup:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
    return loader.construct_mapping(node)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def read_yaml(path: Path, shown: str) -> dict[str, Any]:
    """Parse one YAML file into a mapping; ConfigError (naming `shown`) if unreadable or not a mapping."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError([ConfigIssue(shown, "", "file not found")]) from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError([ConfigIssue(shown, "", f"cannot read: {e}")]) from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        what = " ".join(x for x in (e.context, e.problem) if x)
        raise ConfigError([ConfigIssue(shown, where, f"not valid YAML: {what}")]) from None
    except yaml.YAMLError as e:
        raise ConfigError([ConfigIssue(shown, "", f"not valid YAML: {e}")]) from None
    if data is None:
        raise ConfigError([ConfigIssue(shown, "", "file is empty")])
    if not isinstance(data, dict):
        raise ConfigError(
            [ConfigIssue(shown, "", f"expected a mapping of sections, got a {type(data).__name__}")]
        )
    return data


# ---------------------------------------------------------------------------------- Mission


@dataclass(frozen=True)
class Mission:
    """A validated mission: the typed document plus where it came from."""

    config: MissionConfig
    path: Path  # the mission file as given
    config_path: Path | None  # the referenced config file, if any
    overrides: tuple[Override, ...] = ()

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def vehicle_ids(self) -> tuple[str, str]:
        return self.config.vehicle_ids

    @property
    def plan(self) -> Plan | None:
        return self.config.plan

    def trajectory(self) -> tuple[ReferenceTrajectory, float]:
        """The plan as a bar reference on the plan's clock, and the plan's end time [s]."""
        if self.plan is None:
            raise ValueError(f"{self.path}: the mission has no plan to fly")
        try:
            return plan_trajectory(self.plan.timeline())
        except ValueError as e:
            raise ValueError(f"{self.path}: {e}") from None

    def system_params(self) -> SystemParams:
        return self.config.system_params()

    def m_hat(self) -> float:
        """Expected bar mass for the feedforward [kg] ('known' = bar.mass, 'unknown' = 0)."""
        return self.config.m_hat_value()

    def base_gains(self) -> BaseGains | None:
        return self.config.base_gains()

    def gains(self) -> tuple[VehicleGains, VehicleGains]:
        """Per-vehicle gains: explicit (gains.per_vehicle) or designed from gains.base (section VI)."""
        pv = self.config.gains.per_vehicle
        if pv is not None:
            a, b = self.vehicle_ids
            return pv[a].to_vehicle(), pv[b].to_vehicle()
        base = self.base_gains()
        assert base is not None
        from flightapp.core.gains import design_gains

        return design_gains(self.system_params(), base)

    def saturations(self) -> Saturations:
        return self.config.saturations.to_core()

    def thrust_models(self) -> tuple[ThrustModel, ThrustModel]:
        return self.config.thrust_models()

    def controller_config(self) -> ControllerConfig:
        return ControllerConfig(
            params=self.system_params(),
            gains=self.gains(),
            m_hat=self.m_hat(),
            saturations=self.saturations(),
        )


# ------------------------------------------------------------------------------------ loading


def _display(path: Path) -> str:
    return os.path.normpath(str(path))


def _issues_from_validation(
    exc: ValidationError,
    file_of: dict[str, str],
    default_file: str,
    overrides: list[tuple[tuple[Segment, ...], Override]],
) -> list[ConfigIssue]:
    out: list[ConfigIssue] = []
    for err in exc.errors(include_url=False):
        loc: tuple[Segment, ...] = tuple(err["loc"])
        ctx = err.get("ctx") or {}
        sub = ctx.get("error")
        pairs = (
            [(loc + s, r) for s, r in sub.issues]
            if isinstance(sub, FieldIssues)
            else [(loc, _reason(err))]
        )
        for full, reason in pairs:
            file = file_of.get(str(full[0]), default_file) if full else default_file
            for oloc, ov in overrides:
                n = min(len(oloc), len(full))
                if oloc[:n] == full[:n]:
                    reason += f" (value from --set {ov.text})"
                    break
            out.append(ConfigIssue(file, format_loc(full), reason))
    return out


def _fields_at(loc: tuple[Segment, ...]) -> list[str]:
    tp: Any = MissionConfig
    try:
        for seg in loc:
            tp = child_type(tp, seg)
        tp = unwrap_type(tp)
    except Exception:
        return []
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return list(tp.model_fields)
    return []


def _reason(err: ErrorDetails) -> str:
    typ, msg, loc = err["type"], err["msg"], tuple(err["loc"])
    value = err.get("input")
    if loc == ("format_version",) and typ != "missing":
        return f"unsupported format_version {value!r}: this flightapp reads format_version {FORMAT_VERSION}"
    if typ == "missing":
        if loc and isinstance(loc[-1], int):
            return (
                "missing element (a position is [x, y, z])"
                if len(loc) > 1 and loc[-2] in ("position", "min", "max")
                else "missing element"
            )
        return "required field is missing"
    if typ == "extra_forbidden":
        fields = _fields_at(loc[:-1])
        near = difflib.get_close_matches(str(loc[-1]), fields, n=1)
        if near:
            return f"unknown key (did you mean {near[0]!r}?)"
        return f"unknown key (allowed: {', '.join(fields)})" if fields else "unknown key"
    if typ in ("too_short", "too_long") and loc == ("vehicles",):
        n = len(value) if isinstance(value, list) else "?"
        return f"exactly two vehicles are required, got {n}"
    if typ in ("model_type", "model_attributes_type", "dict_type"):
        return f"expected a mapping (key: value), got {_show(value)}"
    if typ == "list_type":
        return f"expected a list, got {_show(value)}"
    if typ == "string_pattern_mismatch" and loc[-1:] == ("id",):
        return (
            f"must be a short name: a letter, then letters, digits, '_' or '-', got {_show(value)}"
        )
    if typ == "value_error":
        return msg.removeprefix("Value error, ")
    reason = msg.replace("Input should be", "must be", 1)
    reason = reason[0].lower() + reason[1:] if reason else typ
    if typ == "float_type" and isinstance(value, str):
        try:
            float(value)
            return f"expected a number, got the string {value!r} (unquote it; YAML reads 1e3 as text, write 1.0e3)"
        except ValueError:
            pass
    if not isinstance(value, dict | list):
        reason += f", got {_show(value)}"
    return reason


def _show(value: Any) -> str:
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return repr(value)


def _merge_config(
    doc: dict[str, Any],
    mission_path: Path,
    shown: str,
    issues: list[ConfigIssue],
    file_of: dict[str, str],
) -> Path | None:
    """Resolve `config:` (relative to the mission file) into doc, in place; returns its path."""
    ref = doc.pop("config", None)
    if ref is None:
        return None
    if not isinstance(ref, str) or not ref:
        issues.append(
            ConfigIssue(shown, "config", f"must be a path to a config file, got {_show(ref)}")
        )
        return None
    cpath = Path(os.path.normpath(ref if os.path.isabs(ref) else mission_path.parent / ref))
    cshown = _display(cpath)
    try:
        cdoc = read_yaml(cpath, cshown)
    except ConfigError as e:
        if e.issues[0].reason == "file not found":
            issues.append(
                ConfigIssue(shown, "config", f"referenced config file not found: {cshown}")
            )
        else:
            issues.extend(e.issues)
        return cpath
    fv = cdoc.get("format_version")
    if fv is None:
        issues.append(ConfigIssue(cshown, "format_version", "required field is missing"))
    elif type(fv) is not int or fv != FORMAT_VERSION:
        issues.append(
            ConfigIssue(
                cshown,
                "format_version",
                f"unsupported format_version {fv!r}: this flightapp reads format_version {FORMAT_VERSION}",
            )
        )
    for key in cdoc:
        if key in _CONFIG_FILE_KEYS:
            continue
        if key in MISSION_ONLY_KEYS or key == "config":
            issues.append(
                ConfigIssue(
                    cshown,
                    str(key),
                    "not allowed in a config file (it belongs in the mission file)",
                )
            )
        else:
            near = difflib.get_close_matches(str(key), _CONFIG_FILE_KEYS, n=1)
            hint = (
                f"did you mean {near[0]!r}?" if near else f"allowed: {', '.join(_CONFIG_FILE_KEYS)}"
            )
            issues.append(ConfigIssue(cshown, str(key), f"unknown key ({hint})"))
    for key in SYSTEM_KEYS:
        file_of[key] = cshown
        if key not in cdoc:
            continue
        if key in doc:
            issues.append(
                ConfigIssue(
                    shown,
                    key,
                    f"given both here and in the referenced config {cshown}: "
                    "keep one (or override a field with --set)",
                )
            )
            continue
        doc[key] = cdoc[key]
    return cpath


def _context(doc: dict[str, Any]) -> dict[str, float]:
    """Raw values that per-field checks may use before the whole document validates."""
    bar = doc.get("bar")
    length = bar.get("length") if isinstance(bar, dict) else None
    ok = (
        isinstance(length, int | float)
        and not isinstance(length, bool)
        and 0 < length < float("inf")
    )
    return {"bar_length": float(length)} if ok else {}  # type: ignore[arg-type]


def load_mission(path: str | Path, overrides: Sequence[str | Override] = ()) -> Mission:
    """Load, override, validate. Raises ConfigError listing every problem found.

    `path` is a mission file (name, plan, ...; the system inline or via `config: FILE`) or a bare
    config file (then the mission is named after the file and has no plan).
    """
    mission_path = Path(path)
    shown = _display(mission_path)
    issues: list[ConfigIssue] = []
    parsed: list[Override] = []
    for ov in overrides:
        if isinstance(ov, Override):
            parsed.append(ov)
            continue
        try:
            parsed.append(parse_override(ov))
        except OverrideError as e:
            issues.append(e.issue)
    try:
        doc = read_yaml(mission_path, shown)
    except ConfigError as e:
        raise ConfigError([*e.issues, *issues]) from None

    file_of: dict[str, str] = {}
    is_bare_config = "config" not in doc and not any(k in doc for k in MISSION_ONLY_KEYS)
    config_path = _merge_config(doc, mission_path, shown, issues, file_of)
    if is_bare_config:
        doc["name"] = mission_path.stem

    applied: list[tuple[tuple[Segment, ...], Override]] = []
    for ov in parsed:
        try:
            applied.append((apply_override(doc, ov, MissionConfig), ov))
        except OverrideError as e:
            issues.append(e.issue)

    try:
        cfg = MissionConfig.model_validate(doc, context=_context(doc))
    except ValidationError as e:
        for issue in _issues_from_validation(e, file_of, shown, applied):
            if issue not in issues:  # a check made both per field and per system reports once
                issues.append(issue)
        raise ConfigError(issues) from None
    if issues:
        raise ConfigError(issues)
    return Mission(config=cfg, path=mission_path, config_path=config_path, overrides=tuple(parsed))

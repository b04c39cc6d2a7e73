"""The campaign file: a base mission, distributions over `--set` paths, random faults, a size, a seed.

    format_version: 1
    name: hover_spread
    mission: ../missions/hover.yaml        # relative to this file
    set: ["vehicles[0].link.backend=pymavlink"]   # fixed overrides, applied to every sample
    samples: 200
    seed: 1
    vary:                                  # any `--set` path -> a distribution
      vehicles[0].mass: {uniform: [1.998, 2.442]}
      gains.base.kp_x: {normal: {mean: 2.0, std: 0.2}}
      sim.mocap_latency_s: {choice: [0.002, 0.01]}
    faults:                                # each drawn per sample with `probability`
      - {kind: [mocap_drop, drop_link], target: [astec, tarot], at: {uniform: [2.0, 8.0]},
         duration: {uniform: [0.1, 0.5]}, probability: 0.5}
    max_duration_s: 400

Validated like a mission: every problem is a ConfigIssue naming this file, the field, the reason
(the CLI exits 2). The base mission with one drawn sample is loaded too, so that a path naming no
field of the schema, or a range the schema refuses, is found before any flight.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import Field, ValidationError, model_validator

from flightapp.config import ConfigError, ConfigIssue
from flightapp.config.fields import NonEmptyText, Positive, Real, Strict
from flightapp.config.loader import _display, read_yaml
from flightapp.config.overrides import OverrideError, format_loc, parse_override
from flightapp.config.sim import FaultKind, SimFault

FORMAT_VERSION = 1
Probability = Annotated[float, Field(strict=True, ge=0, le=1, allow_inf_nan=False)]
Scalar = float | int | str | bool


class Uniform(Strict):
    uniform: tuple[Real, Real] = Field(description="[low, high)")

    @model_validator(mode="after")
    def _ordered(self) -> Uniform:
        if self.uniform[1] < self.uniform[0]:
            raise ValueError(f"uniform: low {self.uniform[0]:g} > high {self.uniform[1]:g}")
        return self


class NormalParams(Strict):
    mean: Real
    std: Annotated[float, Field(strict=True, ge=0, allow_inf_nan=False)]
    min: Real | None = Field(None, description="clip below (e.g. a mass stays positive)")
    max: Real | None = None


class Normal(Strict):
    normal: NormalParams


class Choice(Strict):
    choice: Annotated[list[Scalar], Field(min_length=1)]


Distribution = Uniform | Normal | Choice


class FaultDraw(Strict):
    """One random fault: its kind and target drawn uniformly from the lists, its times from the
    distributions; injected in a sample with `probability`."""

    kind: Annotated[list[FaultKind], Field(min_length=1)]
    target: Annotated[list[NonEmptyText], Field(min_length=1)]
    at: Uniform | Normal = Field(description="plan time [s] (clock: plan)")
    duration: Uniform | Normal | None = Field(None, description="[s]; omitted: permanent")
    delay: Uniform | Normal | None = Field(None, description="[s], for the mocap delay kinds")
    direction: Literal["in", "out", "both"] = "both"
    probability: Probability = 1.0

    @model_validator(mode="after")
    def _combinations(self) -> FaultDraw:
        # every kind x target pair must be a fault the world accepts: found here, not at sample 137
        for kind in self.kind:
            for target in self.target:
                try:
                    SimFault(
                        kind=kind,
                        target=target,
                        at=0.0,
                        duration=None if self.duration is None else 1.0,
                        delay=None if self.delay is None else 0.01,
                    )
                except ValidationError as e:
                    reason = e.errors(include_url=False)[0]["msg"].removeprefix("Value error, ")
                    raise ValueError(f"kind {kind} with target {target!r}: {reason}") from None
        return self


class CampaignSpec(Strict):
    format_version: Literal[1]
    name: NonEmptyText
    mission: NonEmptyText = Field(description="the base mission, relative to the campaign file")
    set: list[NonEmptyText] = Field(default_factory=list, description="fixed PATH=VALUE overrides")
    samples: Annotated[int, Field(strict=True, ge=1, le=10_000_000)]
    seed: Annotated[int, Field(strict=True, ge=0)]
    vary: dict[NonEmptyText, Distribution] = Field(default_factory=dict)
    faults: list[FaultDraw] = Field(default_factory=list)
    max_duration_s: Positive = Field(600.0, description="a flight's hard cap (flight clock) [s]")


def fault_kinds() -> tuple[str, ...]:
    return get_args(FaultKind)


class Campaign:
    """A validated campaign: the spec, the base mission's path, and a digest of what defines the
    samples (a results file made by another campaign is refused on resume)."""

    def __init__(self, spec: CampaignSpec, path: Path) -> None:
        self.spec = spec
        self.path = path
        self.mission_path = (path.parent / spec.mission).resolve()

    @property
    def digest(self) -> str:
        # not `samples`: a campaign grown from 50 to 200 samples resumes its first 50
        doc = self.spec.model_dump(mode="json", exclude={"samples"})
        doc["mission_text"] = self.mission_path.read_text(encoding="utf-8")
        blob = json.dumps(doc, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def _issues(exc: ValidationError, shown: str) -> list[ConfigIssue]:
    out = []
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        # a union's member name (uniform / normal / choice) in the location says nothing
        loc = tuple(s for s in loc if s not in ("Uniform", "Normal", "Choice"))
        msg = err["msg"].removeprefix("Value error, ").replace("Input should be", "must be", 1)
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif err["type"] == "missing":
            msg = "required field is missing"
        elif not isinstance(err.get("input"), dict | list) and err["type"] != "value_error":
            msg += f", got {err.get('input')!r}"
        out.append(ConfigIssue(shown, format_loc(loc), msg))
    # one message per location (a union reports each of its members)
    seen: dict[tuple[str, str], ConfigIssue] = {}
    for issue in out:
        seen.setdefault((issue.path, issue.reason), issue)
    return list(seen.values())


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file and its base mission with sample 0's overrides; raises
    ConfigError naming the campaign file, the field and the reason."""
    from flightapp.campaign.sampling import draw
    from flightapp.config import load_mission

    p = Path(path)
    shown = _display(p)
    doc = read_yaml(p, shown)
    try:
        spec = CampaignSpec.model_validate(doc)
    except ValidationError as e:
        raise ConfigError(_issues(e, shown)) from None
    issues: list[ConfigIssue] = []
    for i, text in enumerate(spec.set):
        try:
            parse_override(text)
        except OverrideError as e:
            issues.append(ConfigIssue(shown, f"set[{i}]", e.issue.reason))
    for key in spec.vary:
        try:
            parse_override(f"{key}=0")
        except OverrideError as e:
            issues.append(ConfigIssue(shown, f"vary.{key}", e.issue.reason))
    campaign = Campaign(spec, p)
    if not campaign.mission_path.is_file():
        issues.append(ConfigIssue(shown, "mission", f"no such file {str(campaign.mission_path)!r}"))
    if issues:
        raise ConfigError(issues)
    sample = draw(spec, 0)
    try:
        load_mission(campaign.mission_path, [*spec.set, *sample.overrides])
    except ConfigError as e:
        raise ConfigError(
            [
                ConfigIssue(
                    shown,
                    _field_of(spec, issue),
                    f"{issue} (the base mission with sample 0's values)",
                )
                for issue in e.issues
            ]
        ) from None
    return campaign


def _field_of(spec: CampaignSpec, issue: ConfigIssue) -> str:
    """The campaign field a mission issue comes from: the varied path it names, else `mission`."""
    for key in spec.vary:
        if issue.path.startswith(key) or (key.startswith(issue.path) and issue.path):
            return f"vary.{key}"
    if issue.path.startswith("sim.faults") and spec.faults:
        return "faults"
    return "mission"


def as_json(value: Any) -> str:
    """A value as a `--set` VALUE: JSON is YAML, and floats round-trip exactly."""
    return json.dumps(value)

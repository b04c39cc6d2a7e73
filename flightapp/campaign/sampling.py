"""Drawing a campaign's samples: pure, seeded per sample.

Sample k's values come from its own generator, numpy's PCG64 seeded with (campaign seed, k): sample
k is the same whatever order the samples run in, whether the campaign was resumed, and however many
samples the campaign has. Each sample also draws the SITL world's seed (mocap noise, jitter), unless
the campaign sets or varies `sim.seed` itself.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from flightapp.campaign.spec import CampaignSpec, Choice, Distribution, FaultDraw, Normal, Scalar

SIM_SEED = "sim.seed"


@dataclass(frozen=True, slots=True)
class DrawnFault:
    kind: str
    target: str
    at: float
    duration: float | None
    delay: float | None
    direction: str

    def as_yaml(self) -> str:
        doc: dict[str, object] = {"kind": self.kind, "target": self.target, "at": self.at}
        if self.duration is not None:
            doc["duration"] = self.duration
        if self.delay is not None:
            doc["delay"] = self.delay
        if self.kind == "drop_link":
            doc["direction"] = self.direction
        return json.dumps(doc)

    def label(self) -> str:
        return f"{self.kind}:{self.target}"


@dataclass(frozen=True, slots=True)
class Sample:
    id: int
    values: tuple[tuple[str, Scalar], ...]  # (a `--set` path, its drawn value), in the spec's order
    faults: tuple[DrawnFault, ...]

    @property
    def overrides(self) -> tuple[str, ...]:
        """The `--set` overrides that make this sample (after the campaign's fixed `set`)."""
        out = [f"{path}={json.dumps(value)}" for path, value in self.values]
        if self.faults:
            out.append("sim.faults=[" + ", ".join(f.as_yaml() for f in self.faults) + "]")
        return tuple(out)


def value_of(dist: Distribution, rng: np.random.Generator) -> Scalar:
    if isinstance(dist, Choice):
        return dist.choice[int(rng.integers(len(dist.choice)))]
    if isinstance(dist, Normal):
        p = dist.normal
        x = float(rng.normal(p.mean, p.std))
        if p.min is not None:
            x = max(x, p.min)
        if p.max is not None:
            x = min(x, p.max)
        return x
    lo, hi = dist.uniform
    return float(rng.uniform(lo, hi))


def _fault(d: FaultDraw, rng: np.random.Generator) -> DrawnFault | None:
    # every draw is made whether or not the fault is injected: the stream stays aligned
    inject = bool(rng.random() < d.probability)
    kind = d.kind[int(rng.integers(len(d.kind)))]
    target = d.target[int(rng.integers(len(d.target)))]
    at = max(0.0, float(value_of(d.at, rng)))
    duration = None if d.duration is None else float(value_of(d.duration, rng))
    delay = None if d.delay is None else float(value_of(d.delay, rng))
    if not inject:
        return None
    # a drawn time of 0 or less is no duration the world accepts: the shortest one it can act on
    floor = 1e-3
    return DrawnFault(
        kind,
        target,
        at,
        None if duration is None else max(floor, duration),
        None if delay is None else max(floor, delay),
        d.direction,
    )


def draw(spec: CampaignSpec, k: int) -> Sample:
    """Sample k of the campaign (0 <= k < spec.samples)."""
    if not 0 <= k < spec.samples:
        raise IndexError(f"sample {k} outside 0..{spec.samples - 1}")
    rng = np.random.default_rng([spec.seed, k])
    values: list[tuple[str, Scalar]] = [(path, value_of(d, rng)) for path, d in spec.vary.items()]
    world_seed = int(rng.integers(0, 2**31 - 1))
    fixed_seed = any(s.split("=", 1)[0].strip() == SIM_SEED for s in spec.set)
    if SIM_SEED not in spec.vary and not fixed_seed:
        values.append((SIM_SEED, world_seed))
    faults = tuple(f for f in (_fault(d, rng) for d in spec.faults) if f is not None)
    return Sample(k, tuple(values), faults)

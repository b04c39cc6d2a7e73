"""Property: every broken mission is refused by `flightapp fly --sim` with exit 2, a message naming
the file and a field, no traceback, and before the flight starts (run_flight is never reached).

Missions are the valid inline paper mission with one to three mutations: duplicate vehicle ids,
system ids or ports, connection URLs MAVSDK refuses, gains failing the stability certificate, wrong
types, missing required fields, values out of range. The real CLI entry runs in-process.
"""

from __future__ import annotations

import contextlib
import copy
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flightapp.cli import main
from flightapp.runtime import launch
from tests.config.helpers import inline_mission_doc, write
from tests.fuzz.common import FED

Doc = dict[str, Any]
Mutation = Callable[[Doc], None]

# "  FILE: FIELD: reason" (ConfigError.format); FIELD a path like vehicles[1].link.url
ISSUE_LINE = re.compile(r"^  (?P<file>\S+): (?P<field>[A-Za-z_][\w-]*(\[\d+\]|\.[\w-]+)*): \S")
BASE = inline_mission_doc()


def _at(doc: Doc, path: tuple[str | int, ...]) -> Any:
    for key in path:
        doc = doc[key]  # type: ignore[index]
    return doc


def _setter(path: tuple[str | int, ...], value: Any) -> Mutation:
    def mutate(doc: Doc) -> None:
        _at(doc, path[:-1])[path[-1]] = value

    return mutate


def _deleter(path: tuple[str | int, ...]) -> Mutation:
    def mutate(doc: Doc) -> None:
        del _at(doc, path[:-1])[path[-1]]

    return mutate


def _leaves(node: Any, at: tuple[str | int, ...] = ()) -> list[tuple[str | int, ...]]:
    if isinstance(node, dict):
        return [p for k, v in node.items() for p in _leaves(v, (*at, k))]
    if isinstance(node, list) and not all(isinstance(x, int | float) for x in node):
        return [p for i, v in enumerate(node) for p in _leaves(v, (*at, i))]
    return [at]


def _copy_link_field(field: str) -> Mutation:
    def mutate(doc: Doc) -> None:
        doc["vehicles"][1]["link"][field] = doc["vehicles"][0]["link"][field]

    return mutate


REQUIRED = [
    ("name",), ("format_version",), ("bar",), ("bar", "mass"), ("bar", "length"), ("gains",),
    ("gains", "base", "k_r"), ("gains", "base", "ki_z"), ("plan", "steps", 0, "goto", "position"),
    *[
        (("vehicles", i, *rest))
        for i in (0, 1)
        for rest in (("id",), ("mass",), ("cable_length",), ("d",), ("thrust",),
                     ("thrust", "max_thrust_n"), ("link",), ("link", "backend"),
                     ("link", "flavour"), ("link", "url"))
    ],
]

vehicle = st.sampled_from((0, 1))
port = st.integers(1, 65535)
bad_port = st.one_of(st.just(0), st.integers(65536, 10**6))
# URLs of each MAVSDK scheme, broken in one part (config/crosscheck.py lists MAVSDK's answers)
bad_mavsdk_url = st.one_of(
    st.builds("udpin://0.0.0.0:{}".format, bad_port),
    st.builds("udpin://{}:{}".format, st.sampled_from(["", "localhost", "::1", "1.2.3"]), port),
    st.builds("udpout://{}:{}".format, st.sampled_from(["", "0.0.0.0", "a_b"]), port),
    st.builds("tcpout://127.0.0.1{}".format, st.sampled_from(["", ":", ":0", ":x", "/"])),
    st.builds("serial:///dev/ttyACM0:{}".format, st.sampled_from([0, 300, 4800, 250000])),
    st.builds("{}://127.0.0.1:{}".format, st.sampled_from(["UDPIN", "udpin:", "http", "tcp4"]), port),
    st.just("tcp://nowhere"),
)
mutation: st.SearchStrategy[Mutation] = st.one_of(
    st.just(_copy_link_field("system_id")),
    st.just(_copy_link_field("url")),
    st.just(_setter(("vehicles", 1, "id"), BASE["vehicles"][0]["id"])),
    st.builds(lambda url: _setter(("vehicles", 0, "link", "url"), url), bad_mavsdk_url),
    # past the closed-form limits (kp_x > -0.026, ki_z < 7.08 for the paper system)
    st.builds(lambda v: _setter(("gains", "base", "kp_x"), v), st.floats(-50.0, -1.0)),
    st.builds(lambda v: _setter(("gains", "base", "ki_z"), v), st.floats(20.0, 500.0)),
    st.builds(_deleter, st.sampled_from(REQUIRED)),
    st.builds(
        _setter,
        st.sampled_from(_leaves(BASE)),
        st.sampled_from([{"bogus": 1}, [[1]], "x1", None]),
    ),
    st.builds(lambda i, v: _setter(("vehicles", i, "mass"), v), vehicle, st.floats(-10.0, 0.0)),
    st.builds(lambda i, v: _setter(("vehicles", i, "cable_length"), v), vehicle,
              st.floats(-5.0, 0.0)),
    st.builds(lambda i, v: _setter(("vehicles", i, "link", "system_id"), v), vehicle,
              st.one_of(st.integers(-5, 0), st.integers(256, 10**4))),
    st.builds(lambda i, v: _setter(("vehicles", i, "thrust", "curve"), v), vehicle,
              st.floats(1.001, 10.0)),
    st.builds(lambda v: _setter(("bar", "length"), v), st.floats(-3.0, 0.0)),
)


@pytest.fixture
def flight_never_starts(monkeypatch: pytest.MonkeyPatch) -> None:
    def run_flight(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("a broken mission reached run_flight")

    monkeypatch.setattr(launch, "run_flight", run_flight)


def _fly(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    # --auto-ports: the SITL world's ports are OS-chosen, so no verdict depends on this machine
    rc = main(["fly", str(path), "--sim", "--auto-ports", "--yes", "--no-tui"])
    out = capsys.readouterr()
    return rc, out.out + out.err


def test_the_unbroken_mission_reaches_the_flight(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The property's base case: without a mutation the mission gets as far as run_flight."""

    def run_flight(*args: Any, **kwargs: Any) -> Any:
        raise launch.LaunchError("reached")

    monkeypatch.setattr(launch, "run_flight", run_flight)
    rc, text = _fly(write(tmp_path, BASE), capsys)
    assert rc == 2
    assert "flightapp: reached" in text


@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(mutations=st.lists(mutation, min_size=1, max_size=3))
def test_a_broken_mission_is_refused_with_exit_2(
    mutations: list[Mutation],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    flight_never_starts: None,
) -> None:
    doc = copy.deepcopy(BASE)
    for mutate in mutations:
        # an earlier mutation may have removed or replaced the place: the others still apply
        with contextlib.suppress(KeyError, IndexError, TypeError):
            mutate(doc)
    path = write(tmp_path, doc)
    FED["fly: broken missions"] += 1
    rc, text = _fly(path, capsys)
    assert rc == 2, text
    assert "Traceback" not in text
    lines = [m for line in text.splitlines() if (m := ISSUE_LINE.match(line))]
    assert lines, text
    assert all(m["file"] == str(path) for m in lines), text

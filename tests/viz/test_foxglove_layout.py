"""The shipped Foxglove layout: what the generator writes, and every message path it plots names a
number in a /control record."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import msgspec

from flightapp.log.records import ErrorState, encode_record
from flightapp.viz.foxglove_layout import PLOT_PATHS, layout_json
from tests.viz.test_foxglove_scene import record

SHIPPED = Path(__file__).parents[2] / "foxglove" / "flightapp-layout.json"


def _resolve(doc: Any, path: str) -> Any:
    for name, index in re.findall(r"\.(\w+)|\[(\d+)\]", path):
        doc = doc[name] if name else doc[int(index)]
    return doc


def test_the_shipped_layout_is_the_generated_one() -> None:
    assert SHIPPED.read_text() == layout_json(), (
        "regenerate: python -m flightapp.viz.foxglove_layout > foxglove/flightapp-layout.json"
    )


def test_every_plotted_path_is_a_number_of_the_control_record() -> None:
    flying = msgspec.structs.replace(
        record(),
        u=(1.0, 2.0, 3.0, 4.0, 5.0, 6.0),
        xi=(0.1, 0.2),
        err=ErrorState(p=(0.0, 0.0, 0.0), yaw=0.01),
    )
    doc = json.loads(encode_record(flying))
    paths = [p for _, series in PLOT_PATHS for p, _ in series]
    shipped = SHIPPED.read_text()
    for p in paths:
        assert p in shipped
        topic, _, rest = p.partition(".")
        assert topic == "/control"
        assert isinstance(_resolve(doc, "." + rest), float), p
    assert isinstance(_resolve(doc, ".phase"), str)  # the state-transitions panel's path


def test_the_mode_panel_reads_each_autopilots_mode_from_the_link_record() -> None:
    from flightapp.links.base import LinkTraffic
    from flightapp.runtime.linkstats import LinkMeter

    meter = LinkMeter([])
    tr = LinkTraffic("a", "udpin://0.0.0.0:1", 10, 0, 0, 100, 5000, 3000, 0, 0, None, None)
    rec = meter.sample(1.0, (tr, tr), (("OFFBOARD", True), ("GUIDED_NOGPS", True)))
    doc = json.loads(encode_record(rec))
    shipped = SHIPPED.read_text()
    for i, mode in enumerate(("OFFBOARD", "GUIDED_NOGPS")):
        path = f"/link.links[{i}].mode"
        assert path in shipped
        assert _resolve(doc, path.partition("/link")[2]) == mode

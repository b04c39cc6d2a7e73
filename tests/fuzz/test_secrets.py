"""The MAVLink signing key never appears in a log record, an event, the summary, an exception text
or a repr. A flight is started with signed links and ends at once (no autopilot answers: connect
times out): everything it recorded (/flight start record, events, /summary), everything it logged,
the config dump, the link settings and the link errors are searched for the key (raw, hex, base64).

Note: the mission schema has no signing-key field (yet): the key is put into the LinkSettings the
launcher builds from the config, which is where a configured key would end up."""

from __future__ import annotations

import asyncio
import base64
import dataclasses
import json
import logging
from pathlib import Path

import pytest

from flightapp.clock import WallClock
from flightapp.config import load_mission
from flightapp.links.base import LinkError
from flightapp.links.pymavlink_link import PymavlinkLink
from flightapp.log.flightlog import FlightLogWriter, read_log
from flightapp.mocap.adapters import body_map
from flightapp.mocap.receiver import MocapReceiver
from flightapp.runtime.app import FlightRuntime, RuntimeOptions
from flightapp.runtime.launch import link_settings

KEY = bytes.fromhex("5ec2e7" * 10 + "ab1e")  # 32 bytes, easy to spot
NEEDLES = (
    KEY.hex(),
    KEY.hex().upper(),
    KEY.hex()[8:40],  # any long piece of it
    repr(KEY),
    repr(KEY)[2:-1],
    str(list(KEY))[1:-1],  # as a list of ints
    base64.b64encode(KEY).decode(),
    KEY.decode("latin-1"),
)
MISSION = Path(__file__).resolve().parents[2] / "missions" / "hover.yaml"


def assert_no_key(text: str, where: str) -> None:
    for n in NEEDLES:
        assert n not in text, f"signing key found in {where}"


def everything_in(log: Path) -> str:
    """Every message of every channel of a flight log (the Foxglove ones too) and its metadata,
    decompressed, as text: where a key that reached the log would be."""
    from mcap.reader import make_reader

    with open(log, "rb") as fh:
        reader = make_reader(fh)
        parts = [repr(md.metadata) for md in reader.iter_metadata()]
        for _schema, channel, message in reader.iter_messages():
            parts.append(channel.topic)
            parts.append(message.data.decode("latin-1"))
    return "\n".join(parts)


@pytest.mark.timeout(30)
@pytest.mark.asyncio
async def test_signing_key_never_logged(
    caplog: pytest.LogCaptureFixture, tmp_path: Path
) -> None:
    caplog.set_level(logging.DEBUG)
    mission = load_mission(MISSION)
    base = link_settings(
        mission, ("udpin://127.0.0.1:0", "udpin://127.0.0.1:0"), ("pymavlink", "pymavlink")
    )
    settings = tuple(dataclasses.replace(s, signing_key=KEY) for s in base)
    clock = WallClock()
    links = (PymavlinkLink(settings[0], clock), PymavlinkLink(settings[1], clock))
    receiver = MocapReceiver(body_map(mission), clock)
    flog = FlightLogWriter(tmp_path / "flight.mcap")
    rt = FlightRuntime(
        mission,
        clock,
        links,
        receiver,
        flog,
        RuntimeOptions(assume_yes=True, connect_timeout_s=0.2, mocap_timeout_s=0.2),
    )
    summary = await asyncio.wait_for(rt.run(), 20.0)
    for link in links:
        await link.close()
    assert summary.aborted  # nobody answered
    flog.close()
    topics = {r.topic for r in read_log(flog.path)}
    assert {"/flight", "/event", "/summary"} <= topics
    texts = {
        "the flight log (every channel, metadata)": everything_in(flog.path),
        "summary": repr(summary) + json.dumps(summary.as_json(), default=repr),
        "events": repr(rt.events),
        "logging": "\n".join(
            f"{r.getMessage()} {r.exc_text or ''} {r.args!r}" for r in caplog.records
        ),
        "config dump": mission.config.model_dump_json() + repr(mission.config),
        "link settings": "".join(repr(s) + str(s) for s in settings),
        "link status / counters": "".join(repr(k.status()) + repr(k.counters) for k in links),
        "snapshot": repr(rt.snapshot()),
    }
    for where, text in texts.items():
        assert_no_key(text, where)
    # the search does find a key where there is one (asdict ignores repr=False)
    with pytest.raises(AssertionError, match="signing key found"):
        assert_no_key(repr(dataclasses.asdict(settings[0])), "asdict")


def test_signing_key_not_in_link_errors() -> None:
    mission = load_mission(MISSION)
    s = link_settings(
        mission, ("udpin://127.0.0.1:0", "udpin://127.0.0.1:0"), ("pymavlink", "mavsdk")
    )
    short = KEY[:31]
    with pytest.raises(LinkError) as e:
        PymavlinkLink(dataclasses.replace(s[0], signing_key=short), WallClock())
    for n in (short.hex(), repr(short)):
        assert n not in str(e.value)
        assert n not in repr(e.value)
    from flightapp.links.mavsdk_link import MavsdkLink

    with pytest.raises(LinkError) as e2:
        MavsdkLink(dataclasses.replace(s[1], signing_key=KEY), WallClock())
    assert_no_key(str(e2.value) + repr(e2.value), "MavsdkLink error")


def test_signing_key_not_in_the_mock_autopilots_config_repr() -> None:
    from flightapp.sim.autopilot import AutopilotConfig

    assert_no_key(repr(AutopilotConfig("px4", signing_key=KEY)), "AutopilotConfig repr")

"""The report: success rates by parameter, distributions, failure modes ranked with a repro."""

from __future__ import annotations

import shlex
from pathlib import Path

import numpy as np
import pytest

from flightapp.campaign.report import rates_by, summarize
from flightapp.campaign.results import Row, write_rows
from flightapp.cli import main


def synthetic(n: int = 40) -> list[Row]:
    """Flights fail when the mass is high (> 1.8) or the latency 0.02 s: known answers."""
    rng = np.random.default_rng(0)
    out: list[Row] = []
    for k in range(n):
        mass = float(rng.uniform(1.0, 2.0))
        lat = [0.002, 0.02][k % 2]
        heavy, late = mass > 1.8, lat == 0.02 and k % 4 == 1
        mode = "completed" if not (heavy or late) else ("thrust # %" if heavy else "mocap late")
        out.append(
            {
                "sample_id": k,
                "campaign_digest": "d",
                "mission": "missions/hover.yaml",
                "set": "vehicles[0].link.backend=pymavlink",
                "overrides": f"bar.mass={mass!r}\nsim.mocap_latency_s={lat}",
                "p:bar.mass": mass,
                "p:sim.seed": 1000 + k,  # drawn per sample: not a parameter of the report
                "p:sim.mocap_latency_s": lat,
                "faults": "",
                "mode": mode,
                "completed": mode == "completed",
                "safe": True,
                "bar_rms_m": float(rng.uniform(0.001, 0.01)),
                "settling_s": None,
                "wall_s": 10.0,
            }
        )
    return out


def test_rates_and_failure_modes_from_known_rows() -> None:
    rows = synthetic()
    s = summarize(rows)
    ok = sum(1 for r in rows if r["mode"] == "completed")
    assert (s.n, s.ok) == (40, ok)
    assert "sim.seed" not in dict(s.by_param)
    mass = dict(s.by_param)["bar.mass"]
    assert sum(r.n for r in mass) == 40
    assert mass[-1].rate < mass[0].rate  # the heavy quarter fails
    lat = {r.label: r for r in dict(s.by_param)["sim.mocap_latency_s"]}
    assert set(lat) == {"0.002", "0.02"}
    assert lat["0.002"].rate > lat["0.02"].rate
    counts = {m.mode: m.count for m in s.modes}
    assert counts == {
        mode: sum(1 for r in rows if r["mode"] == mode) for mode in ("thrust # %", "mocap late")
    }
    assert [m.count for m in s.modes] == sorted((m.count for m in s.modes), reverse=True)
    for m in s.modes:
        ex = next(r for r in rows if r["sample_id"] == m.example)
        assert ex["mode"] == m.mode
        words = shlex.split(m.command)
        assert words[:4] == ["flightapp", "fly", "missions/hover.yaml", "--sim"]
        sets = [words[i + 1] for i, w in enumerate(words) if w == "--set"]
        assert sets == ["vehicles[0].link.backend=pymavlink", *str(ex["overrides"]).split("\n")]


def test_unsafe_end_is_a_failure_even_when_completed() -> None:
    rows = synthetic(8)
    rows[0] |= {"completed": True, "safe": False, "mode": "NOT SAFE: completed"}
    s = summarize(rows)
    assert "NOT SAFE: completed" in {m.mode for m in s.modes}
    assert rates_by(rows, "faults")[0].label == "none"


def test_cli_report_writes_markdown_and_pngs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    results = tmp_path / "r.csv"
    write_rows(results, synthetic())
    out = tmp_path / "rep"
    assert main(["campaign", "report", str(results), "-o", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "Success (plan completed, everything at rest)" in md
    assert "thrust # %" in md
    assert "flightapp fly missions/hover.yaml --sim" in md
    for png in ("success_by_parameter.png", "distributions.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({png})" in md
    assert main(["campaign", "report", str(tmp_path / "none.csv"), "-o", str(out)]) == 2
    assert main(["campaign", "report", str(results)]) == 2
    assert "give the results file and -o DIR" in capsys.readouterr().err


def test_transitions_settling_counts_the_never_settled() -> None:
    rows = synthetic(6)
    for k, r in enumerate(rows):
        r |= {
            "tr0_label": "move 1 m at 80 s",
            "tr0_err_m": 0.001 * (k + 1),
            "tr0_settle_s": None if k < 2 else float(k),
            "tr0_overshoot_m": 0.0,
        }
    rows[5]["tr0_err_m"] = None  # that flight ended before the transition's window
    rows[5]["tr0_settle_s"] = None
    metrics = {label: vals for _, label, vals in summarize(rows).metrics}
    assert metrics["settling after move 1 m at 80 s [s] (never: 2 of 5)"] == (2.0, 3.0, 4.0)
    assert len(metrics["error at the end of move 1 m at 80 s's window [m]"]) == 5

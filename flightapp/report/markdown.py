"""`flightapp report LOG.mcap [-o report.md]`: a short Markdown report of a flight log — the summary
figures (the /summary record), the events (/event), and the paper's Fig. 5 panels
(flightapp.report.plot.plot_flight) as a PNG beside the report, linked from it."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

from flightapp.log.flightlog import mission_name, read_log
from flightapp.log.records import EventRecord, LinkRecord, SummaryRecord


def _f(x: float | None, spec: str, unit: str = "", scale: float = 1.0) -> str:
    if x is None or not math.isfinite(x):
        return "—"
    return f"{scale * x:{spec}}{(' ' + unit) if unit else ''}"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _outcome(summary: SummaryRecord) -> str:
    if summary.completed:
        return "**COMPLETED**"
    if summary.aborted:
        return f"**ABORTED**: {summary.abort_reason}"
    return f"**NOT COMPLETED**: {summary.abort_reason}"


def _how_it_ended(summary: SummaryRecord | None, events: Sequence[EventRecord]) -> list[str]:
    """The report's first lines: the outcome, its reason and time, how the bar came down."""
    if summary is None:
        return []
    abort = next(
        (e for e in events if e.kind.value == "fault" and e.text.startswith("abort:")), None
    )
    if summary.aborted and abort is not None:
        head = f"**ABORTED** at T+{abort.t:.2f} s: {summary.abort_reason}."
    else:
        head = _outcome(summary) + "."
    lines = [head]
    end = summary.end
    if end is not None:
        td = end.bar_touchdown_mps
        if td is not None:
            lines.append(f"The bar touched down at {td:.2f} m/s after the control stopped.")
        elif not summary.completed:
            lines.append("The bar was on the ground when the control stopped.")
        if end.at_rest:
            rest = f"Everything at rest, both disarmed, at T+{end.t_end:.2f} s"
        else:
            rest = f"Not at rest when the log stopped (T+{end.t_end:.2f} s)"
        if end.bar_err_m is not None:
            rest += f"; the bar {100.0 * end.bar_err_m:.1f} cm from its last reference"
        lines.append(rest + ".")
    return [" ".join(lines), ""]


def _count(n: int | None) -> str:
    return "—" if n is None else str(n)


def _links(records: Sequence[LinkRecord]) -> list[str]:
    """Per vehicle: the mean throughput over the flight (counts / the last record's time), the
    busiest second's uplink and its share of the capacity, losses both ways, reconnects; — where
    the backend cannot know (MAVSDK owns its transport)."""
    if not records:
        return []
    last = records[-1]
    lines = [
        "## Links",
        "",
        "| vehicle | up, mean [B/s] | up, busiest second [B/s] | down, mean [B/s] | setpoints "
        "[1/s] | lost (sequence gaps) | dropped at the queue | reconnects |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for k, f in enumerate(last.links):
        span = last.t if last.t > 0 else None
        peaks = [r.links[k] for r in records if r.links[k].tx_bytes_per_s is not None]
        peak = max(peaks, key=lambda g: g.tx_bytes_per_s or 0.0) if peaks else None
        busiest = "—" if peak is None else _f(peak.tx_bytes_per_s, ".0f")
        if peak is not None and peak.tx_share is not None:
            busiest += f" ({100.0 * peak.tx_share:.0f} % of {peak.capacity_bytes_per_s:.0f})"
        mean_up = None if f.tx_bytes is None or span is None else f.tx_bytes / span
        mean_dn = None if f.rx_bytes is None or span is None else f.rx_bytes / span
        sp = None if span is None else f.tx_setpoints / span
        reconnects = None if f.connects is None else max(0, f.connects - 1)
        lines.append(
            f"| {_cell(f.vehicle)} | {_f(mean_up, '.0f')} | {busiest} | {_f(mean_dn, '.0f')} | "
            f"{_f(sp, '.1f')} | {_count(f.rx_lost)} | {_count(f.tx_dropped_queue)} | "
            f"{_count(reconnects)} |"
        )
    return [*lines, ""]


def render_report(
    log_path: Path,
    summary: SummaryRecord | None,
    events: Sequence[EventRecord],
    figure: str | None,
    figure_error: str | None = None,
    mission: str | None = None,
    links: Sequence[LinkRecord] = (),
) -> str:
    lines = [f"# Flight report: {mission or log_path.stem}", ""]
    lines += _how_it_ended(summary, events)
    lines += [f"Log: `{log_path}`", ""]
    lines += ["## Summary", ""]
    if summary is None:
        lines += [
            "No `/summary` record: the flight did not end cleanly (the log stops where the "
            "writer stopped).",
            "",
        ]
    else:
        outcome = _outcome(summary)
        end = summary.end
        lines += [
            "| figure | value |",
            "|---|---|",
            f"| outcome | {_cell(outcome)} |",
            f"| duration | {_f(summary.duration_s, '.1f', 's')} |",
            f"| bar position error, RMS over the plan | "
            f"{_f(summary.bar_pos_err_rms_m, '.2f', 'cm', 100.0)} |",
            # the plan's last cycle: for an aborted flight not where the bar ended (below)
            f"| bar position error, the plan's last cycle | "
            f"{_f(summary.bar_pos_err_final_m, '.2f', 'cm', 100.0)} |",
            f"| bar yaw error, the plan's last cycle | "
            f"{_f(summary.bar_yaw_err_final_deg, '.2f', 'deg')} |",
        ]
        if end is not None:
            lines += [
                f"| bar at rest: distance from its last reference | "
                f"{_f(end.bar_err_m, '.2f', 'cm', 100.0)} |",
                f"| bar touchdown speed after the control stopped | "
                f"{_f(end.bar_touchdown_mps, '.2f', 'm/s')} |",
                f"| at rest (both disarmed, every body still) | "
                f"{f'T+{end.t_end:.2f} s' if end.at_rest else 'no: the monitor timed out'} |",
            ]
        tmin, tmax = summary.tension_min_N, summary.tension_max_N
        for vid in tmin:
            lines.append(
                f"| tension {_cell(str(vid))}, min / max over the plan | "
                f"{_f(tmin.get(vid), '.1f')} / {_f(tmax.get(vid), '.1f', 'N')} |"
            )
        lines.append("")
    lines += _links(links)
    lines += ["## Events", ""]
    if not events:
        lines += ["(none recorded)", ""]
    else:
        lines += ["| t [s] | kind | event |", "|---:|---|---|"]
        for e in events:
            lines.append(f"| {_f(e.t, '.2f')} | {_cell(e.kind.value)} | {_cell(e.text)} |")
        lines.append("")
    lines += ["## Fig. 5", ""]
    if figure is not None:
        lines += [
            "Bar position and attitude, each vehicle's position and control input, the integral "
            "terms and the estimated tensions (`flightapp plot`).",
            "",
            f"![Fig. 5 panels]({figure})",
            "",
        ]
    else:
        lines += [f"No figure: {figure_error}", ""]
    return "\n".join(lines)


def write_report(log_path: Path, out: Path) -> Path:
    """Write the report to `out` and the figure to `out` with .png; returns `out`."""
    summary: SummaryRecord | None = None
    events: list[EventRecord] = []
    links: list[LinkRecord] = []
    n = 0
    for rec in read_log(log_path, topics={"/summary", "/event", "/link"}):
        if isinstance(rec.data, LinkRecord):
            links.append(rec.data)
            continue
        n += 1
        if isinstance(rec.data, SummaryRecord):
            summary = rec.data
        elif isinstance(rec.data, EventRecord):
            events.append(rec.data)
    if summary is not None and len(summary.events) > len(events):
        events = list(summary.events)  # complete, where the log's last /event records are not
    if n == 0:
        raise ValueError(f"{log_path}: no /event or /summary records (is it a flightapp log?)")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig_path = out.with_suffix(".png")
    figure: str | None = None
    figure_error = None
    try:
        from flightapp.report.plot import plot_flight

        plot_flight(log_path, fig_path)
        figure = os.path.relpath(fig_path, out.parent)
    except ValueError as e:  # no control cycles: the flight never armed
        figure_error = str(e)
    text = render_report(
        log_path, summary, events, figure, figure_error, mission_name(log_path), links
    )
    out.write_text(text + "\n")
    return out

"""The Foxglove layout shipped in foxglove/flightapp-layout.json, built with the SDK's typed layout
classes (foxglove.layouts) so that every panel and field is one the SDK knows (docs/foxglove.md).

    python -m flightapp.viz.foxglove_layout > foxglove/flightapp-layout.json

Tabs: "Flight" (the 3D scene in the world frame, the events log, the flight phase and both
autopilots' modes), "Fig. 5" (the
paper's Fig. 5 panels from /control: bar position and reference, bar yaw, each vehicle's position,
each vehicle's u_i, the integral terms xi, the tensions). Message paths name the /control record's
fields (flightapp.log.records.ControlRecord); a test checks each against a real log.
"""

from __future__ import annotations

import sys

import foxglove.layouts as fl

from flightapp.viz.foxglove_scene import (
    BAR_POSE_TOPIC,
    LOG_TOPIC,
    REFERENCE_POSE_TOPIC,
    SCENE_TOPIC,
    WORLD_FRAME,
)

__all__ = ["PLOT_PATHS", "layout", "layout_json"]

# one list per Fig. 5 panel: (title, [(message path, label)])
PLOT_PATHS: list[tuple[str, list[tuple[str, str]]]] = [
    (
        "(a) bar position [m] (and reference)",
        [(f"/control.bar.p[{k}]", f"p {a}") for k, a in enumerate("xyz")]
        + [(f"/control.ref.p[{k}]", f"p* {a}") for k, a in enumerate("xyz")],
    ),
    ("(b) bar yaw error [rad]", [("/control.err.yaw", "psi - psi*")]),
    (
        "(c, d) vehicle positions [m]",
        [
            (f"/control.vehicles[{i}].p[{k}]", f"p{i + 1} {a}")
            for i in range(2)
            for k, a in enumerate("xyz")
        ],
    ),
    (
        "(e, f) control inputs u_i [N]",
        [
            (f"/control.u[{3 * i + k}]", f"u{i + 1},{a}")
            for i in range(2)
            for k, a in enumerate("xyz")
        ],
    ),
    ("(g) integral terms xi [m s]", [(f"/control.xi[{i}]", f"xi{i + 1}") for i in range(2)]),
    ("cable tensions [N]", [(f"/control.tensions[{i}]", f"T{i + 1}") for i in range(2)]),
]


def _plot(title: str, paths: list[tuple[str, str]]) -> fl.PlotPanel:
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=p, label=lab, enabled=True) for p, lab in paths],
            show_legend=True,
            is_synced=True,
        ),
    )


def layout() -> fl.Layout:
    three_d = fl.ThreeDeePanel(
        title="flight (world ENU, z up)",
        config=fl.ThreeDeeConfig(
            follow_tf=WORLD_FRAME,
            topics={
                SCENE_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                BAR_POSE_TOPIC: fl.BaseRendererPoseTopicSettings(visible=False),
                REFERENCE_POSE_TOPIC: fl.BaseRendererPoseTopicSettings(visible=False),
            },
        ),
    )
    events = fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render=LOG_TOPIC))
    phase = fl.StateTransitionsPanel(
        title="flight phase",
        config=fl.StateTransitionsConfig(
            paths=[
                fl.StateTransitionsSeries(value="/control.phase", label="phase"),
                # each autopilot's mode as reported, from the 1 Hz /link record
                *(
                    fl.StateTransitionsSeries(
                        value=f"/link.links[{i}].mode", label=f"vehicle {i + 1} mode"
                    )
                    for i in range(2)
                ),
            ]
        ),
    )
    flight = fl.SplitContainer(
        direction="row",
        items=[
            fl.SplitItem(proportion=2, content=three_d),
            fl.SplitItem(
                proportion=1,
                content=fl.SplitContainer(
                    direction="column",
                    items=[fl.SplitItem(proportion=2, content=events), fl.SplitItem(content=phase)],
                ),
            ),
        ],
    )
    plots = [_plot(title, paths) for title, paths in PLOT_PATHS]
    fig5 = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(
                content=fl.SplitContainer(
                    direction="row", items=[fl.SplitItem(content=p) for p in plots[k : k + 2]]
                )
            )
            for k in range(0, len(plots), 2)
        ],
    )
    return fl.Layout(
        content=fl.TabContainer(
            selected_tab_index=0,
            tabs=[
                fl.TabItem(title="Flight", content=flight),
                fl.TabItem(title="Fig. 5", content=fig5),
            ],
        )
    )


def layout_json() -> str:
    """The layout as the shipped file holds it (indented, for a readable diff)."""
    import json

    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"


if __name__ == "__main__":
    sys.stdout.write(layout_json())

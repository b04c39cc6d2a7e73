"""The operator dashboard (Textual): a separate process attached to a flight's control socket, or to a
flight log (replay). See docs/dashboard.md.

- `render`: pure formatting (sparklines, gauges, the top-down sketch), Rich renderables only.
- `source`: where snapshots come from and commands go: the control socket (`SocketSource`).
- `replay`: a flight log's /control and /event records turned into FlightSnapshots (`ReplayLog`,
  `ReplaySource`).
- `app`: the Textual app (`DashboardApp`).
"""

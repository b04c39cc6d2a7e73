"""Flight logs: MCAP (typed JSON records with a JSON Schema per channel, opens in Foxglove and
PlotJuggler; docs/flight-log.md) and MAVLink .tlog."""

"""Flight logs: MCAP (JSON-encoded channels, opens in Foxglove and PlotJuggler) and MAVLink .tlog."""

"""Vehicle links: how the flight runtime talks to each autopilot (pymavlink or MAVSDK backend)."""

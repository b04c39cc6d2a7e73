"""MAVLink plumbing shared by the flight links and the SITL mock autopilots: URLs, UDP endpoints and
free ports, autopilot mode tables, signing."""

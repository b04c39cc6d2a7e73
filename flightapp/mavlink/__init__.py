"""MAVLink plumbing shared by the flight links: URLs, UDP endpoints, autopilot mode tables."""

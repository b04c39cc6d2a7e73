# The flight of the paper's section VII (Fig. 5), on the system of config/paper_experiment.yaml.
format_version: 1
name: paper_experiment
description: >-
  Hover with the bar at p* = (0.4, -0.5, 0.4) m along y; at ~55 s move +0.5 m in x; at ~60 s turn the
  bar to the x axis; at ~80 s move in y keeping the heading; land.
config: ../config/paper_experiment.yaml

plan:
  steps:
    - goto: {position: [0.4, -0.5, 0.4], yaw_deg: 90.0, at: 0.0}
    - goto: {position: [0.9, -0.5, 0.4], yaw_deg: 90.0, at: 55.0, transition: minjerk, transition_time: 3.0}
    - goto: {position: [0.9, -0.5, 0.4], yaw_deg: 0.0, at: 60.0, transition: minjerk, transition_time: 6.0}
    - goto: {position: [0.9, 0.5, 0.4], yaw_deg: 0.0, at: 80.0, transition: minjerk, transition_time: 5.0}
    - hold: {duration: 40.0}
    - land

mocap:
  system: qualisys
  rate_hz: 100.0
  bar_body: bar
  vehicle_bodies: {astec: astec, tarot: tarot}

safety:
  geofence: {min: [-2.0, -2.5, 0.0], max: [3.0, 2.5, 3.0]}
  max_tilt_deg: 30.0

sim:
  speed: 1.0
  seed: 0
  # Section VII: push the Tarot sideways at ~100 s, the ASTEC at ~110 s (plan time); the bar returns.
  disturbances:
    - {at: 100.0, body: tarot, impulse: [0.0, 2.0, 0.0]}
    - {at: 110.0, body: astec, impulse: [0.0, -1.5, 0.0]}

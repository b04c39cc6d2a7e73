# Smoke test: lift the bar to 1 m, hold ~20 s, land (system of config/paper_experiment.yaml).
format_version: 1
name: hover
config: ../config/paper_experiment.yaml

plan:
  steps:
    - goto: {position: [0.0, 0.0, 1.0], yaw_deg: 0.0, duration: 20.0}
    - land

safety:
  geofence: {min: [-2.0, -2.0, 0.0], max: [2.0, 2.0, 2.5]}

# Smoke test: lift the bar to 1 m, hold ~20 s, land (system of config/paper_experiment.yaml).
format_version: 1
name: hover
config: ../config/paper_experiment.yaml

plan:
  steps:
    - goto: {position: [0.0, 0.0, 1.0], yaw_deg: 0.0, duration: 20.0}
    - land

safety:
  geofence: {min: [-2.5, -2.5, 0.0], max: [2.5, 2.5, 3.5]}  # bar and vehicles (1 m + 1.45 m cable)

# The campaign tests' campaign: the hover with a 2 s hold, a few parameters varied (small and fast).
format_version: 1
name: hover_small
mission: ../../missions/hover.yaml
set:
  - vehicles[0].link.backend=pymavlink
  - "plan={steps: [{goto: {position: [0.0, 0.0, 0.6], yaw_deg: 0.0, duration: 2.0}}, land]}"
samples: 4
seed: 7
vary:
  vehicles[0].mass: {uniform: [1.998, 2.442]}
  m_hat: {uniform: [0.0, 2.22]}
  sim.mocap_noise_m: {uniform: [0.0, 0.002]}
  sim.mocap_latency_s: {choice: [0.002, 0.01]}
faults:
  - {kind: [mocap_drop], target: [bar, tarot], at: {uniform: [0.5, 1.5]}, duration: {uniform: [0.05, 0.2]}, probability: 0.5}
max_duration_s: 200

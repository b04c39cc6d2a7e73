# How robust is the paper's experiment (section VII, missions/paper_experiment.yaml)? Each sample
# flies the whole experiment (hover, +0.5 m in x, the 90 deg turn, +1 m in y, both pushes, land) in
# the lockstep SITL world with:
#   - the vehicles' masses +-10 % (2.22 and 3.53 kg) and the bar's true mass +-10 % (1.48 kg; the
#     app keeps the configured 1.48 kg, m_hat is what its feedforward uses),
#   - the cables +-5 cm (1.45 and 1.2 m),
#   - m_hat between 0 and 1.5 m (0 .. 2.22 kg),
#   - mocap position noise up to 2 mm (std per axis),
#   - the two pushes up to 3x the paper's (2 N s on the Tarot, 1.5 N s on the ASTEC).
# A vehicle's mass and cable are the pair's (the app and the world both use them): a spread of
# pairs, as a lab about to fly a new one would see. One flight is ~157 s of flight clock.
# Run: flightapp campaign campaigns/paper_robustness.yaml -o paper_robustness.parquet
# Report: flightapp campaign report paper_robustness.parquet -o paper_robustness_report
format_version: 1
name: paper_robustness
mission: ../missions/paper_experiment.yaml
set:
  - vehicles[0].link.backend=pymavlink  # both on pymavlink: lockstep time, faster than real time
samples: 200
seed: 2026
vary:
  vehicles[0].mass: {uniform: [1.998, 2.442]}
  vehicles[1].mass: {uniform: [3.177, 3.883]}
  sim.bar_mass_kg: {uniform: [1.332, 1.628]}
  vehicles[0].cable_length: {uniform: [1.40, 1.50]}
  vehicles[1].cable_length: {uniform: [1.15, 1.25]}
  m_hat: {uniform: [0.0, 2.22]}
  sim.mocap_noise_m: {uniform: [0.0, 0.002]}
  sim.disturbances[0].impulse[1]: {uniform: [0.0, 6.0]}    # the Tarot's push, +y [N s]
  sim.disturbances[1].impulse[1]: {uniform: [-4.5, 0.0]}   # the ASTEC's push, -y [N s]
max_duration_s: 400

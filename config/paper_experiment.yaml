# Section VII of the paper: ASTEC-Neo + Tarot FY680 carrying a 2 m bar (flightapp config, format 1).
# SI units. Vehicle 1 of the paper = the first vehicle listed. See docs/config.md.
format_version: 1
description: >-
  Paper section VII: ASTEC-Neo (2.22 kg, 1.45 m cable, d = +1 m) and Tarot FY680 (3.53 kg, 1.2 m cable,
  d = -1 m) lifting a 2 m, 1.48 kg bar with a 0.6 kg plate at each tip.

g: 9.80665  # m/s^2

bar:
  mass: 1.48     # kg, total (aluminium core + PVC + both plates)
  length: 2.0    # m
  geometry:      # J from geometry: uniform rod (1.48 - 2 x 0.6 = 0.28 kg) + the two tip plates
    point_masses:
      - {mass: 0.6, position: 1.0}
      - {mass: 0.6, position: -1.0}

vehicles:
  - id: astec
    description: ASTEC-Neo hexacopter (paper's vehicle 1)
    mass: 2.22          # kg
    cable_length: 1.45  # m
    d: 1.0              # m, attachment point on the bar from its centre of mass
    # ASSUMPTION to calibrate: ~2x the loaded hover thrust ((2.22 + 0.74) kg g = 29.0 N);
    # curve 0 = PX4's THR_MDL_FAC default (linear).
    thrust: {max_thrust_n: 58.0, curve: 0.0}
    link: {backend: mavsdk, flavour: px4, url: "udpin://0.0.0.0:14540", system_id: 1, component_id: 1}
  - id: tarot
    description: Tarot FY680 hexacopter, Pixhawk (paper's vehicle 2)
    mass: 3.53
    cable_length: 1.2
    d: -1.0
    # ASSUMPTION to calibrate: ~2x the loaded hover thrust ((3.53 + 0.74) kg g = 41.9 N);
    # curve 0.65 = ArduPilot's MOT_THST_EXPO default.
    thrust: {max_thrust_n: 84.0, curve: 0.65}
    link: {backend: pymavlink, flavour: ardupilot, url: "udpin://0.0.0.0:14541", system_id: 2, component_id: 1}

# Base gains (section VI); the per-vehicle gains follow from eqs. 30, 33, 35 (flightapp.core.gains).
# SI: k_r, kd_* in 1/s, kp_* in 1/s^2, ki_z in 1/s^3. Chosen with `flightapp check` by a small grid
# search around realistic values: every eigenvalue has Re <= -0.46 1/s (the lateral pendulum mode
# limits the margin); any kd_psi > 0 lowers that margin at k_r = 5, hence kd_psi = 0.
gains:
  base:
    k_r: 5.0
    kp_x: 2.0
    kd_x: 3.0
    kp_y: 2.0
    kd_y: 3.0
    kp_psi: 0.5
    kd_psi: 0.0
    kp_z: 3.0
    kd_z: 3.0
    ki_z: 1.0

# saturations: omitted = the unsaturated law of eq. 13
m_hat: known   # the feedforward uses the bar's mass (xi* = 0)

# companion: the slower UAV-like aircraft of the GPWS scenario suite (sitl-replay
# simulate, JSBSim's c172x at about 50 m/s, 97 kt), read over the defaults of
# config/companion.yaml (which documents every key: meaning, unit, range, default).

schema_version: 1

vehicle:
  # The simulated autopilot: MAVLink system 1, component 1.
  system_id: 1
  component_id: 1

imu:
  # sitl-replay simulate puts the IMU 3.048 m ahead of the c.g. for every aircraft.
  offset_body_m: [3.048, 0.0, 0.0]
  rate_hz: 200.0

smoother:
  # The simulator's sensor noise: accelerometers 0.01 g (m/s^2), gyros 0.1 deg/s (rad/s).
  accel_noise_mps2: 0.0980665
  gyro_noise_radps: 0.0017453293

prediction:
  # 1..5 s ahead: s = 50..250 m at 50 m/s.
  horizons_s: [1.0, 2.0, 3.0, 4.0, 5.0]
  output_rate_hz: 20.0

cones:
  # Utility-category limit of a light aircraft: 4.4 g.
  load_factor_steps: [1.0, 2.0]
  n_max: 4.4

gpws:
  # A light aircraft escapes gently: a 2.5 g pull, rolling at 30 deg/s, climbing turns at
  # 30 deg of bank, and the pull stops at a 10 deg climb. The look-aheads and the buffer
  # are the defaults (at 50 m/s a 15 s warning look-ahead is 750 m of path).
  n_max: 2.5
  roll_rate_dps: 30.0
  bank_limit_deg: 30.0
  escape_climb_deg: 10.0

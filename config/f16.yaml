# companion: the paper's F-16 stream (sitl-replay simulate), read over the defaults
# of config/companion.yaml (which documents every key: meaning, unit, range, default).
# 400 ft/s (121.92 m/s), so the horizons 1..5 s are s = 400..2000 ft along the path.

schema_version: 1

vehicle:
  # The simulated autopilot: MAVLink system 1, component 1.
  system_id: 1
  component_id: 1

imu:
  # The accelerometer sits 10 ft (3.048 m) ahead of the c.g. on the body x axis (R_A, Eq. 9).
  offset_body_m: [3.048, 0.0, 0.0]
  # HIGHRES_IMU at 200 Hz (T = 5 ms, the paper's sample time).
  rate_hz: 200.0

smoother:
  # The paper's sensor noise: accelerometers 0.01 g (m/s^2), gyros 0.1 deg/s (rad/s).
  accel_noise_mps2: 0.0980665
  gyro_noise_radps: 0.0017453293

prediction:
  # 1, 2, 3, 4, 5 s ahead: s = 400, 800, 1200, 1600, 2000 ft at 400 ft/s.
  horizons_s: [1.0, 2.0, 3.0, 4.0, 5.0]
  # Outputs per second on the IMU clock.
  output_rate_hz: 20.0
  # The paper's blend thresholds for the F-16: K_W = 1 below 3 ft/s^3 (0.9144 m/s^3),
  # 0 above 20 ft/s^3 (6.096 m/s^3), linear between.
  jerk_helix_mps3: 0.9144
  jerk_series_mps3: 6.096

cones:
  # The paper's figures: load-factor steps of 1 and 2 g; F-16 structural limit 9 g.
  load_factor_steps: [1.0, 2.0]
  n_max: 9.0

# companion: the embedded default configuration, for a generic fixed-wing UAV.
#
# This file is the documentation of every key: meaning, unit, allowed range and
# default. A config file you pass with --config is read over these defaults, so it
# only needs the keys it changes. Loading is strict: an unknown key, a wrong type
# or a value out of range is an error that names the key (exit status 2).
# Units are in the key names; SI everywhere, degrees only where the name says _deg.
# config/f16.yaml holds the values for the paper's F-16 stream.

# Version of this schema. Must be 1.
schema_version: 1

vehicle:
  # MAVLink system id of the autopilot whose messages we use; others are counted
  # and ignored. Integer 1..255. Default 1.
  system_id: 1
  # Component id of the autopilot. Integer 0..255; 0 accepts any component. Default 1.
  component_id: 1

link:
  # Where the autopilot is, as a pymavlink mavutil URL: "udpin:127.0.0.1:14550",
  # "udpout:10.0.0.1:14550", "tcp:127.0.0.1:5760", "/dev/ttyAMA0,921600", or a
  # .tlog path (replay). --link on the command line overrides it.
  # Default "udpin:127.0.0.1:14550" (UDP listens on loopback only unless named).
  url: "udpin:127.0.0.1:14550"
  # Our own MAVLink component id (MAV_COMP_ID_ONBOARD_COMPUTER = 191). 1..255. Default 191.
  component_id: 191
  # HEARTBEAT rate in Hz. (0, 10]. Default 1.
  heartbeat_rate_hz: 1.0
  # An input stream older than this is stale: the pipeline stops predicting and
  # resets when it comes back. (0, 10] s. Default 0.5.
  stale_after_s: 0.5

imu:
  # IMU (accelerometer) position relative to the c.g. in body FRD axes, metres
  # (R_A of Eq. 9). Each within [-50, 50] m. Default [0, 0, 0].
  offset_body_m: [0.0, 0.0, 0.0]
  # Nominal HIGHRES_IMU rate in Hz: the smoother's sample time is 1/rate. [20, 2000]. Default 200.
  rate_hz: 200.0

smoother:
  # Signal smoother and derivative estimator (paper Sec. II). Accelerometers use
  # an integrator chain of order m = 2, gyros m = 3 (Eqs. 13-15).
  # Accelerometer white-noise standard deviation sigma_v, m/s^2. (0, 10]. Default 0.0981 (0.01 g).
  accel_noise_mps2: 0.0981
  # Gyro white-noise standard deviation sigma_v, rad/s. (0, 1]. Default 0.001745 (0.1 deg/s).
  gyro_noise_radps: 0.001745
  # Process-noise spectral density q of the (m+1)-th derivative (the paper's
  # sigma_w), from `companion tune`. Accelerometer in (m/s^2)^2 / s^5, gyro in
  # (rad/s)^2 / s^7. > 0.
  accel_q: 2000.0
  gyro_q: 50000.0
  # Smoother lag L in samples; null takes L = int(1/|ln lambda_max|) of the gyro
  # filter (the paper's rule, L = 12 at 200 Hz). Integer [0, 200] or null. Default null.
  lag_samples: null

prediction:
  # Prediction horizons in seconds after t0, at most 5 (the waypoint message's
  # limit), each in (0, 60]. Default [1, 2, 3, 4, 5].
  horizons_s: [1.0, 2.0, 3.0, 4.0, 5.0]
  # Outputs per second on the IMU clock. (0, 50]. Default 20.
  output_rate_hz: 20.0
  # How the intrinsic variables k1, k2, dk1/ds are estimated:
  #   "paper": from velocity, acceleration and agility (Eq. 2), literally;
  #   "gyro":  k1, k2 from the body rotation in steady flight (the Frenet frame's
  #            angular velocity is V (k2 t + k1 b)), agility only for transients.
  # Default "gyro".
  intrinsics: "gyro"
  # Blend weight K_W between helix and series from the jerk |d(a_G)/dt|: K_W = 1
  # below jerk_helix_mps3, 0 above jerk_series_mps3, linear between.
  # m/s^3, 0 <= helix < series <= 1000. Defaults 0.9144 and 6.096 (the paper's 3 and 20 ft/s^3).
  jerk_helix_mps3: 0.9144
  jerk_series_mps3: 6.096
  # Below this speed there is no Frenet frame; nothing is predicted. [0, 100] m/s. Default 5.
  min_speed_mps: 5.0
  # Normal acceleration below which flight is straight (frame from the vertical). [0, 10] m/s^2. Default 0.05.
  straight_accel_mps2: 0.05

cones:
  # Normal load-factor steps dn_z of the cones of feasible positions (Eq. 17).
  # Each in (0, 10]. Default [1, 2] as in the paper's figures.
  load_factor_steps: [1.0, 2.0]
  # Structural load-factor limit: n_z + dn_z <= n_max. [1, 15]. Default 4.
  n_max: 4.0

terrain:
  # Terrain model: "flat" (a plane at elevation_msl_m), "srtm" (.hgt tiles in
  # srtm_dir) or "grid" (a GeoTIFF or .npz DEM at grid_file). Default "flat".
  source: "flat"
  # Flat ground elevation above mean sea level, metres. [-500, 9000]. Default 0.
  elevation_msl_m: 0.0
  # Directory of SRTM .hgt tiles (1 or 3 arc-second). Required when source is "srtm".
  srtm_dir: null
  # Gridded DEM file (.tif or .npz). Required when source is "grid".
  grid_file: null
  # Geodetic origin of the NED frame when the autopilot sends no GPS_GLOBAL_ORIGIN:
  # [lat_deg, lon_deg, alt_msl_m], or null to wait for GPS_GLOBAL_ORIGIN.
  origin: null

output:
  # Prediction log (JSON lines), or null for none. Default null.
  predictions_path: null
  # Rotate the log when it reaches this size, MiB. [1, 10000]. Default 100.
  rotate_mib: 100
  # Rotated files kept. [1, 100]. Default 5.
  rotate_keep: 5
  # Write the cone edge paths into the prediction log (large). Default false.
  log_cones: false

# medportd configuration: the one file (default /etc/medport/medport.yaml).
# Units are SI unless a key's name says otherwise. Every key is optional: what is left out takes
# the default shown here. Unknown keys are errors. Override any key on the command line with
# `--set dotted.key=VALUE` (VALUE is YAML).

rt:
  priority: 80            # SCHED_FIFO priority of the loop process, 1..98
  cpus: [1]               # CPU affinity (list of CPU numbers; [] leaves it as is)
  lock_memory: true       # mlockall(MCL_CURRENT|MCL_FUTURE) at start-up

loop:
  rate_hz: 250.0          # tick rate [Hz]; the period is 1/rate_hz
  watchdog_late_ticks: 25 # WATCHDOG=1 pings stop after this many consecutive late ticks

recorder:
  path: /run/medport/recorder.bin   # memory-mapped ring of tick records (read by `medportctl latency`)
  seconds: 60.0                     # length of the ring [s]
  dump_dir: /var/lib/medport/flights # flight-recorder dumps land here on abort or crash
  dump_seconds: 10.0                # history in one dump [s]; also the shortest interval between dumps
  max_dumps: 50                     # dump files kept in dump_dir; the oldest are removed

control:
  socket: /run/medport/control.sock # UNIX stream socket for medportctl (directory created if missing)
  mode: 0660                        # socket file mode (octal: YAML reads a leading 0 as octal)
  group: null                       # group owning the socket (null: the daemon's own group)
  max_clients: 8                    # connections served at once; further ones are closed
  max_line_bytes: 4096              # longest request line [bytes]; longer closes the connection
  max_bytes_per_tick: 16384         # bytes read from all clients in one tick [bytes]

# ---- devices ------------------------------------------------------------------------------
devices:
  qtm: {}       # Qualisys Track Manager RT stream
  imu: {}       # aircraft IMU over the radio modem
  yrc: {}       # YRC1000 micro real-time interface
  gripper: {}   # 4-jaw servo gripper

# ---- frames (calibration) -----------------------------------------------------------------
frames:
  station_from_world:     # QTM world frame expressed in the station frame
    xyz_m: [0.0, 0.0, 0.0]      # [m]
    rpy_rad: [0.0, 0.0, 0.0]    # roll, pitch, yaw [rad], R = Rz(yaw) Ry(pitch) Rx(roll)
  station_from_base:      # robot base (controller ROBOT frame) expressed in the station frame
    xyz_m: [0.0, 0.0, 0.0]      # [m]
    rpy_rad: [0.0, 0.0, 0.0]    # [rad]

# ---- estimation ---------------------------------------------------------------------------
filter:                         # two-stage Kalman filter; noise defaults are the source paper's
  qtm_position_sigma_m: 5.0e-3  # QTM position noise, 1 sigma per axis [m]
  qtm_attitude_sigma_rad: 5.0e-5 # QTM attitude noise, 1 sigma per Euler angle [rad]
  gyro_sigma_radps: 3.0e-3      # IMU angular-rate noise, 1 sigma per axis [rad/s]
  accel_sigma_mps2: 3.0e-2      # IMU specific-force noise, 1 sigma per axis [m/s^2]
  jerk_psd: 30.0                # process noise: white jerk driving the acceleration states [(m/s^3)^2/Hz]
  angular_accel_psd: 1.0        # process noise: white angular acceleration driving the body rates [(rad/s^2)^2/Hz]
  offset_psd: 1.0e-5            # process noise: random walk of the acceleration offsets [(m/s^2)^2/Hz]
  gravity_mps2: 9.80665         # initial z acceleration offset (gravity) [m/s^2]
  initial_velocity_sigma_mps: 1.5 # 1 sigma of the velocity at initialisation [m/s]
  initial_accel_sigma_mps2: 3.5 # 1 sigma of the acceleration at initialisation [m/s^2]
  initial_offset_sigma_mps2: 0.5 # 1 sigma of the acceleration offsets at initialisation [m/s^2]
  initial_rate_sigma_radps: 1.0 # 1 sigma of the body rates at initialisation without a gyro sample [rad/s]
  qtm_gate_chi2: 21.11          # QTM gate: squared Mahalanobis bound (3 dof; 21.11 = P 0.9999); 0 disables
  imu_gate_chi2: 25.9           # IMU gate (gyro, specific force): the same (25.9 = P 0.99999); 0 disables
  gate_reset_after: 12          # consecutive rejections after which those states reset to the measurement
  qtm_stale_s: 0.1              # health flag QTM_STALE after this long without a fused QTM position [s]
  imu_stale_s: 0.02             # health flag IMU_STALE after this long without a fused IMU sample [s]
  position_sigma_limit_m: 0.01  # health flag POSITION_UNCERTAIN above this position 1 sigma [m]

# ---- robot model and limits ---------------------------------------------------------------
robot:
  joint_names: [joint_1_s, joint_2_l, joint_3_u, joint_4_r, joint_5_b, joint_6_t]
  joint_lower_rad: [-3.66519, -3.14159, -5.06145, -3.66519, -3.14159, -3.66519] # HC10DTP-B00 URDF [rad]
  joint_upper_rad: [3.66519, 3.14159, 5.06145, 3.66519, 3.14159, 3.66519]       # [rad]
  max_velocity_radps: [2.26893, 2.26893, 3.14159, 3.14159, 4.36332, 4.36332]    # HC10DTP spec [rad/s]
  inc_factor: 0.5     # INC_FACTOR in every command: per-cycle increment cap = maxIncrement * inc_factor, (0, 1]
  acc_factor: 0.05    # ACC_FACTOR in every command: cap on the increment change = 2 * maxIncrement * acc_factor, (0, 1]

# ---- the catch ----------------------------------------------------------------------------
catch:
  task_space:             # the box T in the station frame where a catch may happen
    x_m: [0.0, 1.2]       # x range (min, max) [m]
    y_m: [-1.2, 1.2]      # y range (min, max) [m]
    z_m: [1.0, 2.0]       # z range (min, max) [m]
    margin_m: 0.05        # how far the TCP may stray outside T before a setpoint is refused [m]

# ---- simulated station --------------------------------------------------------------------
sim:
  seed: 1          # seed of every random process in the simulated station
  aircraft:        # hover-flight model (deviation defaults: the source paper at 5.8 m/s wind)
    setpoint_m: [0.6, 0.0, 1.6]   # hover setpoint in the world (QTM) frame [m]
    heading_rad: 0.0              # yaw setpoint [rad]
    wind_mps: 5.8                 # mean wind [m/s]; deviations scale by 0.3 + 0.7 wind/5.8 (rated 10)
    horizontal_sigma_m: 0.2       # per-axis x/y deviation at 5.8 m/s wind [m]
    vertical_sigma_m: 0.1         # z deviation at 5.8 m/s wind [m]
    roll_3sigma_rad: 0.07         # 3 sigma roll deviation [rad]
    pitch_3sigma_rad: 0.03        # 3 sigma pitch deviation [rad]
    yaw_3sigma_rad: 0.31          # 3 sigma yaw deviation [rad]
    approach_from_m: [3.0, 0.0, 1.0] # approach start relative to the setpoint, outside T [m]
    approach_duration_s: 8.0      # minimum-jerk approach over [0, this] [s]; 0: hover from the start
  qtm: {}          # QTM server simulator
  imu: {}          # IMU radio modem simulator
  robot: {}        # YRC1000 micro controller simulator
  gripper: {}      # gripper simulator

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
  dump_seconds: 10.0                # history in one dump [s]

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
    xyz_m: [0.0, 0.0, 0.75]     # [m]; 0.75 m chosen by `medportd taskspace` (README, motion)
    rpy_rad: [0.0, 0.0, 0.0]    # [rad]

# ---- estimation ---------------------------------------------------------------------------
filter: {}

# ---- robot model and limits ---------------------------------------------------------------
robot:
  joint_names: [joint_1_s, joint_2_l, joint_3_u, joint_4_r, joint_5_b, joint_6_t]
  joint_lower_rad: [-3.66519, -3.14159, -5.06145, -3.66519, -3.14159, -3.66519] # HC10DTP-B00 URDF [rad]
  joint_upper_rad: [3.66519, 3.14159, 5.06145, 3.66519, 3.14159, 3.66519]       # [rad]
  max_velocity_radps: [2.26893, 2.26893, 3.14159, 3.14159, 4.36332, 4.36332]    # HC10DTP spec [rad/s]
  inc_factor: 1.0     # INC_FACTOR in every command: per-cycle increment cap = maxIncrement * inc_factor, (0, 1]; 1.0 = the HC10DTP's rated joint speeds (0.5 saturates S when tracking the hover, benchmarks/tracking.py)
  acc_factor: 0.05    # ACC_FACTOR in every command: cap on the increment change = 2 * maxIncrement * acc_factor, (0, 1]
  # Smoother limits: the smoother uses min(these, controller_cap_fraction * controller cap).
  max_acceleration_radps2: [56.0, 56.0, 78.0, 78.0, 108.0, 108.0] # arm-side joint acceleration (Yaskawa publishes none) [rad/s^2]
  max_jerk_radps3: [10000.0, 10000.0, 10000.0, 10000.0, 10000.0, 10000.0] # joint jerk; the controller has none, benchmarks/tracking.py chose these [rad/s^3]
  controller_cap_fraction: 0.95 # share of INC_MAX/ACC_MAX (less 1 and 2 pulses of rounding) the smoother may use, 0.1..1
  flange_from_tcp:        # gripper TCP expressed in the flange frame (TCP z along the flange x axis, TCP x = -flange z)
    xyz_m: [0.2, 0.0, 0.0]                  # TCP 0.2 m out of the flange [m]: measure on the station
    rpy_rad: [0.0, 1.5707963267948966, 0.0] # [rad]
  # Configuration type (elbow up, wrist not flipped, B > 0): the IK keeps every joint inside
  # these ranges; chosen with `medportd taskspace` (README, motion).
  config_lower_rad: [-2.0, -0.8, -1.45, -1.5, 0.3, -3.5] # [rad]
  config_upper_rad: [2.0, 1.4, 1.4, 1.5, 3.0, 3.5]       # U < pi/2 (stretched), B in (0, pi) [rad]
  ik:                     # damped-least-squares inverse kinematics
    max_iterations: 6             # Gauss-Newton steps per solve (one solve per tick)
    position_tolerance_m: 0.0001  # converged below this TCP position error [m]
    rotation_tolerance_rad: 0.0001 # converged below this TCP rotation error [rad]
    damping: 0.001                # base damping lambda0 (added to the error-dependent |e|^2)
    max_step_rad: 0.3             # largest joint step of one iteration [rad]
    max_condition: 60.0           # Jacobian condition number above which a solution is NEAR_SINGULAR

# ---- the catch ----------------------------------------------------------------------------
catch:
  task_space:             # the box T in the station frame where a catch may happen
    x_m: [0.3, 0.9]       # x range (min, max) [m]; chosen by `medportd taskspace` (README, motion)
    y_m: [-0.5, 0.5]      # y range (min, max) [m]
    z_m: [1.3, 1.7]       # z range (min, max) [m]
    margin_m: 0.05        # how far the TCP may stray outside T before a setpoint is refused [m]

# ---- simulated station --------------------------------------------------------------------
sim:
  seed: 1          # seed of every random process in the simulated station
  aircraft: {}     # hover-flight model
  qtm: {}          # QTM server simulator
  imu: {}          # IMU radio modem simulator
  robot: {}        # YRC1000 micro controller simulator
  gripper: {}      # gripper simulator

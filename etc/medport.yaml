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
  qtm:                    # Qualisys Track Manager RT stream (TCP control, UDP 6DRes stream)
    host: 127.0.0.1       # address of the QTM computer; UDP from any other source address is dropped
    port: 22223           # QTM's little-endian RT TCP port (base port + 1)
    body: aircraft        # rigid body (6D) to follow, by its name in QTM's 6D parameters
    protocol_versions: ["1.25", "1.24", "1.23", "1.22", "1.21"]  # RT versions tried in order (>= 1.21)
    udp_port: 0           # local UDP port QTM streams to (0: the OS picks one; sent in StreamFrames)
    udp_bind_address: 0.0.0.0  # local address the UDP stream socket binds to
    udp_rcvbuf_bytes: 65536    # SO_RCVBUF of the UDP stream socket [bytes]
    frequency_divisor: 1  # stream every n-th captured frame (1: StreamFrames AllFrames)
    connect_timeout_s: 0.5     # TCP connect timeout at set-up [s]
    reply_timeout_s: 2.0       # wait for each set-up reply (welcome, version, parameters) [s]
    reconnect_interval_s: 1.0  # pause between reconnection attempts; attempts never block a tick [s]
    world_axes: [+x, +y, +z]   # world x, y, z as signed QTM global axes ([+x, -z, +y] for QTM with Y up)
    body_axes: [+x, +y, +z]    # body x fwd, y left, z up as signed axes of the rigid body defined in QTM
  imu:                    # aircraft IMU over the radio modem (frame format: README, section Sensors)
    port: /dev/ttyUSB0    # pyserial URL: a device path, a pty path or socket://host:port
    baudrate: 460800      # serial line rate [bit/s]; >= 230400 for 250 Hz of 39-byte frames
    body_axes: [+x, +y, +z]    # body x fwd, y left, z up as signed IMU axes (FRD-mounted IMU: [+x, -y, -z])
    buffer_bytes: 4096    # preallocated receive buffer [bytes]
    reopen_interval_s: 0.5     # pause between attempts to reopen a vanished port [s]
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
filter: {}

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
  aircraft: {}     # hover-flight model
  qtm:             # QTM RT server simulator; probabilities are per frame
    host: 127.0.0.1           # address the simulator listens on
    port: 22223               # TCP port (0: the OS picks one)
    bodies: [aircraft]        # rigid bodies in 6D order; the first follows the truth, others untracked
    frequency_hz: 250.0       # capture rate [Hz]
    position_sigma_m: 0.005   # pose noise, position per axis [m] (source paper)
    rotation_sigma_rad: 5.0e-5  # pose noise, rotation per axis [rad] (source paper)
    outlier_probability: 0.0  # chance of an outlier (position jump)
    outlier_m: 0.1            # size of an outlier's position jump [m]
    gap_probability: 0.0      # chance a detection gap (NaN body) starts
    gap_s: 0.1                # length of a detection gap [s]
    drop_probability: 0.0     # chance a UDP datagram is not sent
    duplicate_probability: 0.0  # chance a UDP datagram is sent twice
    reorder_probability: 0.0  # chance a UDP datagram is held back and sent after the next one
    jitter_s: 0.0             # UDP send delay, uniform in [0, jitter_s] [s]
    reset_period_s: 0.0       # frame number resets to 1 this often (RT-from-file loop; 0: never) [s]
  imu:             # IMU radio modem simulator; probabilities are per frame
    rate_hz: 250.0            # frame rate [Hz]
    gyro_sigma_radps: 0.003   # angular-rate noise per axis [rad/s] (source paper)
    accel_sigma_mps2: 0.03    # specific-force noise per axis [m/s^2] (source paper)
    gyro_bias_radps: [0.0, 0.0, 0.0]  # constant angular-rate bias [rad/s]
    accel_bias_mps2: [0.0, 0.0, 0.0]  # constant specific-force bias [m/s^2]
    dropout_probability: 0.0  # chance a dropout (frames lost) starts
    dropout_s: 0.05           # length of a dropout [s]
    corrupt_probability: 0.0  # chance one byte of a frame is flipped
    byte_loss_probability: 0.0  # chance one byte of a frame is lost
    burst_probability: 0.0    # chance a burst of random bytes precedes a frame
    burst_max_bytes: 64       # longest burst [bytes]
    stall_probability: 0.0    # chance the port stalls (frames held, then delivered at once)
    stall_s: 0.05             # length of a stall [s]
    link_path: null           # symlink kept to the simulator's pty (point devices.imu.port at it); null: none
  robot: {}        # YRC1000 micro controller simulator
  gripper: {}      # gripper simulator

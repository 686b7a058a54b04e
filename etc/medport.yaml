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
  max_bytes_per_tick: 8192          # bytes read from all clients in one tick [bytes]
  max_us_per_tick: 100.0            # time budget of the socket's work per tick (accept, read, answer, close) [us]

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
    stale_s: 0.1               # health STALE when no pose was accepted for this long [s]
    reconnect_interval_s: 1.0  # pause between reconnection attempts; attempts never block a tick [s]
    latency_s: 0.006           # known capture-to-read latency of a frame, from commissioning (shortest seen) [s]
    world_axes: [+x, +y, +z]   # world x, y, z as signed QTM global axes ([+x, -z, +y] for QTM with Y up)
    body_axes: [+x, +y, +z]    # body x fwd, y left, z up as signed axes of the rigid body defined in QTM
  imu:                    # aircraft IMU over the radio modem (frame format: README, section Sensors)
    port: /dev/ttyUSB0    # pyserial URL: a device path, a pty path or socket://host:port
    baudrate: 460800      # serial line rate [bit/s]; >= 230400 for 250 Hz of 39-byte frames
    body_axes: [+x, +y, +z]    # body x fwd, y left, z up as signed IMU axes (FRD-mounted IMU: [+x, -y, -z])
    buffer_bytes: 4096    # preallocated receive buffer [bytes]
    stale_s: 0.05              # health STALE when no sample was accepted for this long [s]
    reopen_interval_s: 0.5     # pause between attempts to reopen a vanished port [s]
    latency_s: 0.003           # known sampling-to-read latency of a frame, from commissioning (paper: < 4 ms) [s]
  yrc:          # YRC1000 micro real-time interface (the controller is the server on every port)
    host: 192.168.255.1         # controller IP address, for TCP and UDP
    motion_port: 50243          # TCP port of START_RT_MODE / STOP_RT_MODE (SimpleMessage MOTION_CTRL)
    status_port: 50241          # TCP port of ROBOT_STATUS (0: do not read the status)
    udp_port: 50244             # UDP port of the real-time stream (44-byte command, 272-byte state)
    connect_timeout_s: 2.0      # TCP connect timeout [s]
    reply_timeout_s: 1.0        # wait for a MOTION_REPLY [s]
    busy_retries: 3             # START answered BUSY (stale loop): STOP then START again, this many times
    hello_delay_s: 0.08         # delay between START's reply and the single UDP hello [s]
    first_state_timeout_s: 30.0 # wait for the first IDLE state after the hello [s] (start-up takes up to ~20 s)
    status_timeout_s: 1.0       # wait for the first ROBOT_STATUS message [s]
    require_motion_possible: true # refuse to start when ROBOT_STATUS says motion_possible = 0 (DEMO_MODE)
    restart_delay_s: 0.5        # maintain(): wait between closing a lost link and START again (the controller must see the old connection close) [s]
    restart_interval_s: 2.0     # maintain(): pause between failed restart attempts [s]
    link_timeout_s: 0.1         # no state packet for this long: health LINK_LOST (a fault) [s]
    sync_grace_cycles: 4        # cycles after (re)entering RUN before a not-IN_SYNC axis counts as OUT_OF_SYNC
    follow_tolerance_rad: 0.002 # feedback-follows-command check: allowed |pos_set - pos_fb| at rest [rad]
    follow_lag_s: 0.25          # allowed lag of pos_fb behind pos_set [s]; adds lag * recent speed to the tolerance; >= dead time + v/(2a) of the servo (~0.18 s with the aircraft)
    follow_fault_s: 0.1         # feedback not following this long: health FEEDBACK_NOT_FOLLOWING (DEMO_MODE) [s]
    frozen_motion_rad: 3.0e-4   # frozen-encoder check: pos_set moved this far while pos_fb stayed bit-identical [rad]
    frozen_s: 0.15              # ... for at least this long (more than the servo dead time): FEEDBACK_NOT_FOLLOWING [s]
    stop_decel_radps2: 10.0     # deceleration cap of the stop ramp before STOP_RT_MODE (also capped by ACC_MAX) [rad/s^2]
    stop_jerk_radps3: 200.0     # jerk cap of the stop ramp [rad/s^3]
    stop_timeout_s: 3.0         # close(): longest ramp and settle before STOP_RT_MODE is sent anyway [s]
    settle_cycles: 5            # cycles at rest (pos_set unchanged) before STOP_RT_MODE is sent
  gripper:      # 4-jaw servo gripper on its own serial link (framed, CRC-checked; see README)
    port: /dev/ttyUSB1          # serial device or pyserial URL (the IMU modem is on ttyUSB0)
    baudrate: 115200            # serial speed [baud]
    feedback_timeout_s: 0.1     # no valid feedback frame for this long: health LINK_LOST [s]
    reopen_interval_s: 0.5      # pause between attempts to reopen a vanished port [s]
    close_torque: 0.6           # default torque limit of a close command, fraction of the servos' maximum (0, 1]
    closed_load: 0.5            # a jaw counts as holding when its load reaches this fraction of the torque limit

# ---- frames (calibration) -----------------------------------------------------------------
frames:
  station_from_world:     # QTM world frame expressed in the station frame
    xyz_m: [0.0, 0.0, 0.0]      # [m]
    rpy_rad: [0.0, 0.0, 0.0]    # roll, pitch, yaw [rad], R = Rz(yaw) Ry(pitch) Rx(roll)
  station_from_base:      # robot base (controller ROBOT frame) expressed in the station frame
    xyz_m: [0.0, 0.0, 0.75]     # [m]; 0.75 m chosen by `medportd taskspace` (README, motion)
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
  accel_bias_window_s: 20.0     # window (time constant) of the fit of the IMU's body-frame specific-force bias [s]; 0 disables
  accel_bias_min_excursion_rad: 0.03 # RMS attitude excursion below which a bias direction is not fitted [rad]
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
  inc_factor: 1.0     # INC_FACTOR in every command: per-cycle increment cap = maxIncrement * inc_factor, (0, 1]; 1.0 = the HC10DTP's rated joint speeds (0.5 saturates S when tracking the hover, benchmarks/tracking.py)
  acc_factor: 0.05    # ACC_FACTOR in every command: cap on the increment change = 2 * maxIncrement * acc_factor, (0, 1]
  # Smoother limits: the smoother uses min(these, controller_cap_fraction * controller cap).
  # Arm-side joint acceleration [rad/s^2]. Yaskawa publishes none: 92 % of the servo's torque limit with the
  # gripper as payload (sim.robot.servo_*acceleration_radps2 at payload_kg 2), so that commands stay inside
  # the axis limits (beyond them the servo lags up to ~50 ms more, DESIGN.md §3). Measure on the station.
  max_acceleration_radps2: [10.0, 10.0, 12.5, 21.3, 21.3, 25.7]
  # Joint jerk [rad/s^3]; the controller has none. benchmarks/tracking.py (servo 2 kg, 30 ms horizon): at 10000 the
  # fixed-duration plans still command 4-8 tick bursts at the acceleration limit (10 % of the ticks on S/U);
  # at 1000-3000 the commanded accelerations follow the target's (p99.9 8 rad/s^2 on S) and y p99 stays 1.3-1.4 mm.
  # Joint acceleration while the gripper holds the aircraft [rad/s^2]: 92 % (as above) of the servo's torque
  # limit with gripper + aircraft as payload (2 + 7.5 kg: 8.1, 8.1, 10.2, 18.3, 18.3, 22.3 in the sim.robot servo
  # model, 1/a linear in the payload). The stop of the held aircraft is planned inside them
  # (catch.decel_joint_use_fraction) and, once the gripper holds, the last check refuses a setpoint whose
  # acceleration grows beyond them. Must not exceed max_acceleration_radps2. Measure on the station.
  held_max_acceleration_radps2: [7.5, 7.5, 9.4, 16.8, 16.8, 20.5]
  # A path sent as planned (the held aircraft's stop, MotionStage.follow) brakes the gripper's roll and pitch,
  # which the smoother left moving (~1e-3 rad), to rest within these (levelling them in one cycle was a joint
  # step the last check refused). The stop's joint fit reserves the tilt brake's joint accelerations: at 5 rad/s^2
  # (the former constant) it asked U for ~3.6 rad/s^2 more than the fit planned (paper seed 45, refused by the
  # held check); the jerk is a sixth of the wrist joints' max_jerk_radps3 (as catch.decel_yaw_recover_jerk_radps3).
  follow_tilt_accel_radps2: 1.0   # [rad/s^2]
  follow_tilt_jerk_radps3: 500.0  # [rad/s^3]
  max_jerk_radps3: [3000.0, 3000.0, 3000.0, 3000.0, 3000.0, 3000.0]
  # Smoother planning horizon for a moving target [s]: Ruckig plans to the target state this far ahead and takes
  # at least this long (0: re-plan time-optimally one cycle ahead, which arrives early, coasts past the target and
  # then loops back at full acceleration). From benchmarks/tracking.py through the simulated servo (2 kg): 12-30 ms
  # track a consistent feed-forward to y p99 1.1-1.4 mm; a noisy one (white noise added to p, v, a in a variant of
  # it, jerk 10000) needs >= 30 ms (20 ms: 31 mm, 30 ms: 19 mm, 40 ms: 9 mm);
  # above 30 ms SYNC converges too slowly for tests/test_catching_motion_loop.py (seed 4 loses the capture window).
  tracking_horizon_s: 0.03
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
  # Geometry of the catch (station frame unless said otherwise; README "The catch").
  catch_point_body_m: [0.0, 0.0, 0.0] # where the closed jaws hold the fuselage, aircraft body frame, from the QTM rigid body origin [m]: measure on the aircraft
  robot_latency_s: 0.044  # setpoint-to-TCP latency the catch inputs are predicted across [s]: ~40 ms servo dead time (source paper) + one 4 ms cycle
  # It must also cover what the estimate still trails the truth by. In the simulated station the command -> TCP chain is 42.3 ms and the
  # estimate trails the truth by ~2.4 ms (what sample-age compensation leaves; sample_age.py: a wait all samples share, e.g. for the tick,
  # is invisible to it), 44.75 +- 0.8 ms in all (benchmarks/command_chain_delay.py, 4 seeds); 0.0423 (the chain alone) left the TCP
  # 1.7 +- 0.8 ms behind the aircraft and SYNC |dy| p99 at 9.1 mm against 7.9 (seeds 1-40). Measure both on the station the same way.
  wait_position_m: [0.6, 0.0, 1.45] # ARMED: TCP waiting point while there is no estimate, inside T [m]
  wait_inset_m: 0.05      # P_T0 keeps this far inside T's faces [m]
  entry_horizon_s: 2.0    # P_T0 looks this far ahead along the estimated velocity [s]
  wait_speed_mps: 0.5     # ARMED: the TCP target moves toward P_T0 at most this fast [m/s] (P_T0 follows the noisy velocity)
  sync_offset_m: 0.12     # SYNC: TCP this far below the catch point, open jaws clear the fuselage [m]
  fuselage_reach_m: 0.6   # ARMED: the fuselage reaches this far along its axis from the catch point, plus the open jaws' own reach [m] (assumption, as sim.world: half length 0.55 + jaws 0.05; measure on the aircraft and gripper)
  fuselage_clearance_m: 0.25 # ARMED: the open jaws are clear of the fuselage's side this far across its axis from the catch point [m] (as sim.world: half width 0.06 + open jaw 0.11 + 0.08 margin)
  jaw_gap_m: 0.05         # ARMED: the fuselage is between the open jaws while its catch point is at most this far across from the gripper's axis [m] (as sim.world: open jaw 0.11 - half width 0.06)
  wait_backoff_m: 0.7     # ARMED: an aircraft too low for the open jaws to wait sync_offset_m below it (T's floor) is waited for this far along its fuselage's axis from the catch point, as far as T allows; beyond fuselage_reach_m the jaws move onto its axis [m] (fuselage_reach_m + 0.1 margin)
  wait_backoff_ramp_m: 0.02 # ... none of it at a vertical clearance of sync_offset_m, all of it from this much less on [m] (the jaw tips clear the underside up to sync_offset_m - fuselage half height - jaw tips: 0.12 - 0.06 - 0.04)
  backoff_lookahead_s: 0.3 # ARMED back-off: a sinking aircraft counts as too low this far ahead (its descent rate x this), and the clearance across its axis grows by its speed toward the jaws' side x this [s] (robot latency 0.044 + the TCP's lag behind a still target, ~0.1, + margin; paper seeds 52, 53)
  approach_speed_mps: 0.5 # ARMED, following the aircraft in T: the target closes the gap from where it waited to the follow target at this speed relative to the aircraft, and the offset below it rises at most this fast [m/s] (a step of up to T's size: 'setpoint refused by the last check'; paper seeds 1-40 at 1.0: 24 caught against 29, 5 refused, 2 strikes)
  approach_offset_m: 0.1  # SYNC: this much deeper while the TCP is off to the side: the open jaws pass under the fuselage [m]
  approach_error_lo_m: 0.01 # ... none of it up to this horizontal tracking error [m]
  approach_error_hi_m: 0.04 # ... all of it from this one on [m] (the jaws open to 0.11 m beside a 0.06 m half-wide fuselage: 0.05 m free)
  escape_speed_mps: 0.5   # ARMED, after the follow target left T through a side face or the ceiling, until the aircraft is fuselage_clearance_m across from the gripper's axis, back in T, or low (floor + sync_offset_m, backoff_lookahead_s ahead): the TCP follows it (feed-forward, its vertical motion too), the offset below the catch point deepening at this speed relative to it to sync_offset_m + approach_offset_m, no deeper than wait_inset_m above T's floor [m/s] (a still wait target there lagged the sinking aircraft: paper 156, rated 8 struck; a step to that depth failed the IK at T's corner under the base: rated 2)
  sync_entry_error_m: 0.005 # ARMED -> SYNC: with the aircraft in T the TCP already follows it; SYNC starts once its horizontal tracking error stays <= this for 5 ticks [m] (SYNC's aim: |Δy| p99 <= 10 mm, issue 11)
  # 5 mm, not 10: at 10 mm SYNC began while the approach offset was still being taken back (the TCP rising 60-70 mm in SYNC's first 0.15 s,
  # moving x/y by up to 8 mm); seeds 1-40 (paper): SYNC |dy| p99 7.9 -> 5.9 mm, |dx| 11.5 -> 8.4, caught 24 -> 26, missed 13 -> 11 (README, sim).
  grip_offset_m: 0.0      # TCP below the catch point with the fuselage in the closed jaws (Δz = 0) [m]
  capture_rise_s: 0.35    # CAPTURE: quintic rise from sync offset to grip height [s] (0.1425 m: peak 0.76 m/s, 6.7 m/s^2; 0.25 s outran the joint accelerations of robot.max_acceleration_radps2: the TCP lagged the rise)
  # F_t and when the capture starts (README "The catch": how F_t is computed).
  f_t_threshold: 0.9      # CAPTURE starts when F_t stays >= this ...
  f_t_hold_ticks: 5       # ... for this many consecutive ticks
  min_sync_s: 0.5         # ... and SYNC has lasted this long [s]: the arm's catch-up transients settle before the grip (the simulated station measured up to 15 m/s^2 in the first 0.2 s)
  f_t_close_threshold: 0.5 # the jaws close at the planned moment only if F_t for the remaining time is >= this
  close_wait_s: 0.1       # ... else they wait up to this long for it before the capture aborts [s]
  # Tolerances, gripper frame (x along the fuselage, y lateral, z up): source paper §2.3.5.
  tolerance_x_m: [-0.06, 0.06]     # Δx ±60 mm [m]
  tolerance_y_m: [-0.02, 0.02]     # Δy ±20 mm [m]
  tolerance_z_m: [-0.045, 0.0]     # Δz -45...0 mm [m]
  tolerance_roll_rad: [-0.3490658503988659, 0.3490658503988659]    # Δroll ±20 deg [rad]
  tolerance_pitch_rad: [-0.08726646259971647, 0.08726646259971647] # Δpitch ±5 deg [rad]
  tolerance_yaw_rad: [-0.17453292519943295, 0.17453292519943295]   # Δyaw ±10 deg [rad]
  wall_decel_mps2: 5.0    # SYNC/CAPTURE: near a face of T the outward target velocity allows a stop at this deceleration inside T + margin [m/s^2] (the last check refuses beyond)
  capture_z_slack_m: 0.015 # CAPTURE: the follow target may be clipped onto T's floor or ceiling by up to this much before the capture counts as leaving T [m] (the Δz tolerance leaves 22.5 mm either side of the grip aim; paper seeds 29, 39 left T by 1-8 mm just before or after CLOSE)
  capture_clearance_m: 0.02 # F_t's room check before CAPTURE wants the capture's targets this far inside the box whose leaving aborts it [m] (prediction error over the rise)
  capture_room_accel_mps2: 0.3 # F_t's room check before CAPTURE: the capture target's whole path to the contact (catch point at constant acceleration) stays inside T by capture_clearance_m + this x t^2/2 at t ahead [m/s^2] (the acceleration the prediction does not know: paper seeds 10, 75 in SYNC, the extrapolation's error over 0.2/0.35/0.5 s is sigma t^2/2 with sigma 0.2-0.55 m/s^2: ~1 sigma; 0.8 (2 sigma) leaves no room at a hover 80 mm under T's ceiling)
  capture_final_accel_mps2: 1.0 # CAPTURE's last robot latency before the planned contact (executed on the held aircraft): the target's horizontal velocity follows the aircraft's predicted acceleration and approaches the fresh prediction's at most at this much more [m/s^2]; its position by at most this x period^2 per tick (paper seed 15: the prediction's tick jitter made Ruckig command +5.8 m/s^2 lateral there, 39 N on the held fuselage; 100: no limit)
  max_contact_speed_mps: [0.3, 0.15, 0.2] # F_t 0 while the TCP velocity error exceeds this along gripper x, y, z [m/s]: the jaws meet the fuselage at that speed (m v / 0.05 s of foam ~ 0.8 max_force_n; assumed)
  tracking_sigma_m: 0.003 # F_t: 1 sigma per axis of the TCP following error at contact beyond today's tracking error [m] (assumed)
  max_tracking_gap_s: 0.308 # abort after this long without a fused QTM position [s] (source paper: ~308 ms to the 20 mm y tolerance)
  # Deceleration of the held aircraft (phase 3). The paper gives no force figures ("determined by
  # practical experiments"; the fuselage is far stiffer along and around than radially): these are
  # assumptions, 1 g along the fuselage, 0.5 g lateral, the weight + 0.5 g vertical. Measure them.
  aircraft_mass_kg: 7.5   # take-off mass [kg] (source paper)
  max_force_n: [75.0, 37.5, 110.0] # permitted force on the fuselage along gripper x, y, z [N] (assumed, see above)
  force_use_fraction: 0.8 # share of max_force_n the profile plans with; the rest covers the servo's following error
  weight_carried_fraction: 1.0 # share of the weight the gripper carries once holding (1: thrust cut at the catch)
  max_decel_mps2: 15.0    # robot side: largest TCP acceleration of the profile per axis [m/s^2] (well inside the joint limits in T)
  decel_jerk_mps3: 150.0  # jerk of the profile per axis [m/s^3]
  decel_yaw_accel_radps2: 5.0 # angular deceleration of the yaw rate [rad/s^2]
  decel_yaw_jerk_radps3: 100.0 # angular jerk of the yaw deceleration [rad/s^3]
  decel_joint_use_fraction: 0.8 # the stop of the held aircraft keeps its joint accelerations (J^-1 at its start, with the velocity term) within this share of robot.held_max_acceleration_radps2: its Cartesian budget is scaled down where the force budget would ask more of the loaded servo (paper seed 67: L at 13 rad/s^2 against 8.1, the axes lagged and braked hard at the end, 39 N lateral); the rest covers the Jacobian's change over the stop and the tilt brake
  decel_at_contact: true  # true: the stop of the held aircraft starts one robot latency before the planned contact (every setpoint executed while the jaws hold is the stop's); false: when the gripper reports holding (then the last ~44 ms of CAPTURE's tracking are executed on the held aircraft: Ruckig's -9 m/s^2 lateral there gave 44 N in paper seed 78). True since the stop keeps to the held joint limits: paper 1-60, rated 1-20, tracking-gaps 1-20 no outcome worse than with false, 78 caught, gaps 9 caught
  decel_recover_jerk_mps3: 500.0 # the stop starts from the commanded state: an acceleration beyond the force budget there is brought back inside at this jerk, per axis [m/s^3] (a step would be a joint jerk the last check refuses; 500 is ~1/3 of robot.max_jerk_radps3 at the TCP's shortest lever in T; assumed)
  decel_yaw_recover_jerk_radps3: 500.0 # likewise for a commanded yaw acceleration beyond decel_yaw_accel_radps2 [rad/s^3] (~1/6 of the T joint's robot.max_jerk_radps3)
  max_overrun_streak: 5   # abort after this many consecutive overrun ticks
  # Gripper timing (the gripper simulator's figures; measure on the gripper).
  gripper_closing_time_s: 0.15   # full open-to-closed travel of the jaws [s]
  gripper_contact_position: 0.35 # jaw position (1 open, 0 closed) where the jaws meet the fuselage
  gripper_latency_s: 0.005       # CLOSE command to the jaws moving [s] (assumed: serial frame + servo)
  jaws_missed_position: 0.2      # jaws closed past this without holding: the capture missed
  grip_confirm_s: 0.1            # after the planned contact, time for the gripper to report holding [s]
  # ABORT: stop, then retreat to P_T0.
  rest_speed_mps: 0.01    # the TCP counts as at rest below this speed [m/s]
  retreat_speed_mps: 0.25 # peak TCP speed of the retreat [m/s]
  retreat_tolerance_m: 0.02 # the retreat is done this close to P_T0 [m]

# ---- the tick handler (medportd/station.py) -----------------------------------------------
station:
  jerk_time_constant_s: 0.02    # low-pass of the jerk estimate for the constant-jerk prediction (0: none) [s]
  qtm_min_rate_hz: 100.0        # QTM frames slower than this over 0.5 s, or No-More-Data: "QTM not measuring" [Hz]
  stall_streak_ticks: 5         # consecutive RUN_STALL states that count as a robot link fault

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
    gap_s_range: null         # [min, max]: each gap's length uniform in it instead of gap_s [s]; null: gap_s
    drop_probability: 0.0     # chance a UDP datagram is not sent
    duplicate_probability: 0.0  # chance a UDP datagram is sent twice
    reorder_probability: 0.0  # chance a UDP datagram is held back and sent after the next one
    jitter_s: 0.0             # UDP send delay, uniform in [0, jitter_s] [s]
    reset_period_s: 0.0       # frame number resets to 1 this often (RT-from-file loop; 0: never) [s]
    latency_s: 0.006          # capture-to-datagram latency [s] (Qualisys: < 6 ms at 160 Hz; 6-7 ms measured at 200 Hz)
    clock_offset_s: 12.5      # QTM's timestamp clock at the simulation's t = 0 [s] (any value: QTM counts from its start)
    clock_drift_ppm: 0.0      # rate error of QTM's timestamp clock against the host's [ppm]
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
    latency_s: 0.003          # sampling-to-serial latency of the radio modem [s] (paper: < 4 ms)
    clock_offset_s: 47.0      # the aircraft clock at the simulation's t = 0 [s] (it runs since boot)
    clock_drift_ppm: 20.0     # rate error of the aircraft clock against the host's [ppm] (crystal: 10-50)
  robot:           # YRC1000 micro controller simulator (python -m medportd.sim.yrc_controller)
    startup_delay_s: 0.5        # StartTrajMode time between hello and first IDLE state [s] (real: up to ~20 s)
    hello_timeout_s: 10.0       # the RT task exits when no hello arrives within this time [s]
    initial_joint_rad: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0] # joint position at simulator start, S L U R B T [rad]
    initial_sequence: 0         # the controller's u8 sequence counter at boot; it persists across START/STOP
    servo_dead_time_s: 0.036    # dead time pos_set -> pos_fb [s]; with the 4 ms cycle the >= 40 ms chain
    servo_lag_s: 0.004          # first-order lag of pos_fb after the dead time [s]: following error v * lag
    # Servo torque limits as joint accelerations [rad/s^2], S L U R B T. Yaskawa publishes none: chosen so
    # that maxSpeed is reached in ~0.15-0.2 s empty, ~0.3 s at the rated payload (typical of 10 kg arms),
    # and so that the paper's "up to ~50 ms" extra lag holds for a step to the hover's top speed (~1 rad/s)
    # with the gripper as payload (v / (2 a) = 46 ms on S/L). Between the two lines 1/a is linear in the
    # payload mass (rigid-body torque model: a = tau / (J + m r^2); medportd.sim.yrc_servo).
    servo_acceleration_radps2: [12.0, 12.0, 15.0, 25.0, 25.0, 30.0]                  # with no payload
    servo_rated_payload_acceleration_radps2: [8.0, 8.0, 10.0, 18.0, 18.0, 22.0]      # at rated_payload_kg
    rated_payload_kg: 10.0      # rated payload of the arm [kg] (HC10DT P: 10 kg)
    payload_kg: 2.0             # payload at the TCP at start [kg]: the gripper (no mass in the paper: assumed)
    speed_feedback: true        # speed-feedback registers available (false: vel_fb, acc_*, dbg_* are zero)
    vel_fb_sign_quirk: true     # report vel_fb without its sign (unsigned join of the speed registers)
    demo_mode: false            # start-up fails: protocol runs, nothing moves, pos_set shows the integrator
    alarm_code: 0               # active alarm from start-up on (0: none): start-up fails as in demo_mode
    alarm_after_s: null         # raise alarm 4321 this long after the loop starts; motion stops [s] (null: never)
    drop_state_probability: 0.0 # probability that a state packet is not sent (the cycle still runs)
    delay_state_probability: 0.0 # probability that a state packet is sent late by delay_state_s
    delay_state_s: 0.003        # delay of a delayed state packet [s]
    silent_after_s: null        # stop sending state packets this long after the loop starts [s] (null: never)
    silent_for_s: null          # how long the silence lasts [s] (null: for good)
    status_server: true         # serve ROBOT_STATUS on the status port
  gripper:         # gripper simulator over a pty
    closing_time_s: 0.15        # full open-to-closed travel time of the jaws [s]
    opening_time_s: 0.15        # full closed-to-open travel time of the jaws [s]
    contact_position: 0.35      # jaw position (1 open, 0 closed) where the jaws meet the fuselage
    feedback_rate_hz: 200.0     # feedback frames per second [Hz]
  world:           # the world of `medportd sim`: start pose, geometry (contact, capture), cameras, held aircraft, run
    robot_start_tcp_m: [0.6, 0.0, 1.35] # the arm starts with its TCP here (station frame, IK); null: sim.robot.initial_joint_rad [m]
    robot_start_yaw_rad: 0.0    # TCP yaw of that start pose [rad]
    aircraft_mass_kg: 7.5       # aircraft mass (source paper) [kg]
    thrust_after_capture: 0.0   # fraction of hover thrust left once held (0: cut; assumption: the autopilot cuts on capture)
    thrust_cut_s: 0.3           # time the thrust takes to fall to that fraction [s] (assumption)
    impact_s: 0.05              # foam absorbs the relative velocity at the catch over this time [s] (assumption)
    fuselage_half_width_m: 0.06 # fuselage half width at the catch point [m] (assumption)
    fuselage_half_height_m: 0.06 # fuselage half height there [m] (assumption)
    fuselage_half_length_m: 0.55 # the fuselage reaches this far fore and aft of the catch point (gripper x) [m] (assumption: a ~1.1 m fuselage for the paper's 1.8 m span, the catch point near its middle; the markers span +-0.35 m)
    jaw_half_length_m: 0.05     # the open jaws and the cradle reach this far fore and aft of the grip centre (gripper x) [m] (assumption)
    jaw_open_half_width_m: 0.11 # lateral distance of an open jaw from the gripper axis [m] (assumption)
    jaw_height_m: 0.04          # open jaw tips above the jaws' grip centre (TCP + catch.grip_offset_m) [m] (assumption; in SYNC they clear the fuselage by sync_offset - b - this)
    palm_clearance_m: 0.005     # the cradle (b + 45 mm below the grip centre) may push this far into the underside (foam) [m]
    occlusion: true             # gripper and arm hide markers from the cameras
    camera_center_m: [0.3, 0.0] # centre of the square of four cameras, station x, y [m] (assumption)
    camera_square_m: 4.0        # edge of the camera square [m] (source paper)
    camera_height_m: 1.2        # camera height, station z [m] (assumption)
    min_markers: 3              # QTM tracks the body with at least this many markers seen by two cameras
    gripper_radius_m: 0.10      # the gripper hides lines of sight within this distance of its axis, cradle to tips [m] (assumption)
    arm_radius_m: 0.07          # the arm hides lines of sight within this distance, elbow-wrist-cradle [m] (assumption)
    arm_after_s: 0.5            # first arm request this long after the start, repeated every 0.1 s [s]
    settle_s: 1.0               # the run goes on this long after its outcome (without --seconds) [s]
    max_seconds: 40.0           # longest run without --seconds (then: timeout) [s]

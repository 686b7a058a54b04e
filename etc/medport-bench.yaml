# medportd on the bench: the daemon with every device, against the four device simulators
# started as separate programs on this machine (README, "The daemon on the bench"). As
# etc/medport-dev.yaml, every run-time file goes into .dev/ of the checkout; the simulators'
# ptys are linked under /tmp/medport-bench/. Everything left out takes the default of
# etc/medport.yaml. Start each program with `--config etc/medport-bench.yaml`.

recorder:
  path: ../.dev/recorder.bin        # the tick ring (the daemon creates .dev/)
  dump_dir: ../.dev/flights         # flight-recorder dumps
control:
  socket: ../.dev/control.sock      # medportctl's socket

devices:
  qtm:
    host: 127.0.0.1                 # python -m medportd.sim.qtm_server (port 22223)
  imu:
    port: /tmp/medport-bench/imu    # python -m medportd.sim.imu_modem --link /tmp/medport-bench/imu
  yrc:
    host: 127.0.0.1                 # python -m medportd.sim.yrc_controller (ports 50243, 50241, 50244)
    hello_delay_s: 0.02
  gripper:
    port: /tmp/medport-bench/gripper  # python -m medportd.sim.gripper --link /tmp/medport-bench/gripper

sim:
  robot:
    startup_delay_s: 0.2            # the bench need not wait like the real controller (up to ~20 s)
    # The rest pose: TCP at (0.6, 0, 1.4) m, inside T (from the zero pose the joint-space path to
    # P_T0 leaves T + margin and the last check holds the arm).
    initial_joint_rad: [-0.2734, 0.3606, -0.4875, 0.0, 2.4189, -0.2734]
  imu:
    link_path: /tmp/medport-bench/imu

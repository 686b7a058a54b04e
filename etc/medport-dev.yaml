# medportd for development, as a normal user, from a checkout of the project.
# Every run-time file goes into .dev/ of the checkout (a relative path in a config file is
# relative to the directory of the file, so medportd and medportctl find the same files from
# wherever they are started). Everything left out takes the default of etc/medport.yaml.
#
#   medportd --config etc/medport-dev.yaml --no-rt --no-devices --seconds 10
#   medportctl status --config etc/medport-dev.yaml
#   medportctl latency --config etc/medport-dev.yaml

recorder:
  path: ../.dev/recorder.bin        # the tick ring (the daemon creates .dev/)
  dump_dir: ../.dev/flights         # flight-recorder dumps
control:
  socket: ../.dev/control.sock      # medportctl's socket

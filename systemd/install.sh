#!/bin/sh
# Install the medportd service files on the station PC. Run as root from the source tree, after
# medportd itself is installed at /usr/local/bin (README, "Install on the station PC"):
#
#   systemd/install.sh
#
# It installs the unit, the service user (systemd-sysusers), the documentation the unit's
# Documentation= points at, and the config template at /etc/medport/medport.yaml (only when
# there is none: an existing, calibrated config is never overwritten). It does not enable or
# start the service: calibrate the config and write the peers drop-in first.
# DESTDIR=DIR installs below DIR and skips the steps that change the running system.
set -eu
cd "$(dirname "$0")/.."
dest="${DESTDIR:-}"
doc="$dest/usr/local/share/doc/medportd"

install -D -m 0644 systemd/medportd.service "$dest/etc/systemd/system/medportd.service"
install -D -m 0644 systemd/medportd.sysusers "$dest/etc/sysusers.d/medportd.conf"
install -D -m 0644 README.md "$doc/README.md"
for page in docs/*.md; do
  install -D -m 0644 "$page" "$doc/docs/$(basename "$page")"
done
config="$dest/etc/medport/medport.yaml"
if [ -e "$config" ]; then
  echo "install.sh: $config exists, left as it is"
else
  install -D -m 0640 etc/medport.yaml "$config"
  echo "install.sh: $config installed from the template: calibrate its frames before starting"
fi

if [ -z "$dest" ]; then
  systemd-sysusers /etc/sysusers.d/medportd.conf
  chgrp medport /etc/medport /etc/medport/medport.yaml
  chmod 0750 /etc/medport
  systemctl daemon-reload
fi

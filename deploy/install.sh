#!/usr/bin/env bash
# Install the offboard flight service on the companion computer (Debian/Ubuntu/Armbian):
#   Odroid XU4 (armhf, 32-bit ARMv7) or a 64-bit board (aarch64: Odroid N2/C4, Raspberry Pi 4/5,
#   Jetson), or x86_64 for a bench machine.
#
#   sudo deploy/install.sh [--prefix /opt/offboard] [--confdir /etc/offboard] [--no-apt]
#                          [--no-venv] [--no-system] [--dry-run]
#
# What it does:
#   - system packages (apt): python3-venv, and on armhf Debian's python3-opencv (PyPI has no
#     opencv-python-headless wheel for armv7l), udev rules for the Kinect v2;
#   - a dedicated system user `offboard` (groups dialout, plugdev) owning /var/lib/offboard;
#   - the code in PREFIX with its own venv (PREFIX/venv). The flight-critical path needs only
#     pymavlink, numpy, scipy, filterpy, PyYAML and eclipse-zenoh (armv7l wheel exists); mavsdk
#     is installed where PyPI has it (aarch64/x86_64: 4.x) and skipped on armhf (only 3.x with
#     mavsdk_server there; the service does not need it);
#   - CONFDIR/offboard.yaml (from mission_configs/flight/odroid.yaml, paths made absolute) and
#     the mission/vehicle/gains/camera files; an existing offboard.yaml is kept;
#   - the systemd unit (Type=notify, watchdog, hardened), log rotation. The unit is NOT enabled:
#     `sudo systemctl start offboard` is the pilot's call.
# --no-system skips user, systemd, logrotate and udev (used by the tests with a temporary root).
set -euo pipefail

PREFIX=/opt/offboard
CONFDIR=/etc/offboard
STATEDIR=/var/lib/offboard
APT=1 VENV=1 SYSTEM=1 DRY=0
while [ $# -gt 0 ]; do
  case "$1" in
    --prefix) PREFIX="$2"; shift 2 ;;
    --confdir) CONFDIR="$2"; shift 2 ;;
    --statedir) STATEDIR="$2"; shift 2 ;;
    --no-apt) APT=0; shift ;;
    --no-venv) VENV=0; shift ;;
    --no-system) SYSTEM=0; shift ;;
    --dry-run) DRY=1; shift ;;
    -h|--help) sed -n '2,25p' "$0"; exit 0 ;;
    *) echo "install.sh: unknown option $1" >&2; exit 2 ;;
  esac
done

SRC="$(cd "$(dirname "$0")/.." && pwd)"
ARCH="$(uname -m)"
run() { if [ "$DRY" = 1 ]; then echo "+ $*"; else "$@"; fi; }

case "$ARCH" in
  armv7l|armv7|armhf) PLATFORM=armhf ;;
  aarch64|arm64) PLATFORM=aarch64 ;;
  x86_64|amd64) PLATFORM=x86_64 ;;
  *) echo "install.sh: unsupported architecture $ARCH" >&2; exit 2 ;;
esac
echo "offboard: installing for $PLATFORM into $PREFIX (config $CONFDIR)"

if [ "$APT" = 1 ]; then
  PKGS="python3 python3-venv python3-dev build-essential libusb-1.0-0"
  [ "$PLATFORM" = armhf ] && PKGS="$PKGS python3-opencv python3-numpy python3-scipy"
  run apt-get update
  # shellcheck disable=SC2086
  run apt-get install -y --no-install-recommends $PKGS
fi

if [ "$SYSTEM" = 1 ]; then
  if ! id offboard >/dev/null 2>&1; then
    run useradd --system --home-dir "$STATEDIR" --shell /usr/sbin/nologin \
      --groups dialout,plugdev offboard
  fi
fi

run install -d -m 0755 "$PREFIX"
for d in offboard vision mission_configs deploy; do
  run rm -rf "${PREFIX:?}/$d"
  run cp -a "$SRC/$d" "$PREFIX/$d"
done
run cp -a "$SRC/pyproject.toml" "$SRC/README.md" "$PREFIX/"

if [ "$VENV" = 1 ]; then
  if [ "$PLATFORM" = armhf ]; then
    # Debian's OpenCV/numpy/scipy are used through the system site packages
    run python3 -m venv --system-site-packages "$PREFIX/venv"
    run "$PREFIX/venv/bin/pip" install --upgrade pip
    run "$PREFIX/venv/bin/pip" install --no-deps "$PREFIX"
    run "$PREFIX/venv/bin/pip" install "pymavlink>=2.4.40" "filterpy>=1.4.5" "PyYAML>=6.0" \
      "eclipse-zenoh>=1.0" "matplotlib>=3.8"
  else
    run python3 -m venv "$PREFIX/venv"
    run "$PREFIX/venv/bin/pip" install --upgrade pip
    run "$PREFIX/venv/bin/pip" install "$PREFIX"
  fi
fi

run install -d -m 0750 "$CONFDIR"
for d in missions vehicles gains camera; do
  run rm -rf "${CONFDIR:?}/$d"
  run cp -a "$SRC/mission_configs/$d" "$CONFDIR/$d"
done
if [ -e "$CONFDIR/offboard.yaml" ]; then
  echo "offboard: keeping the existing $CONFDIR/offboard.yaml"
else
  if [ "$DRY" = 1 ]; then
    echo "+ write $CONFDIR/offboard.yaml"
  else
    sed -e "s#\.\./\(missions\|vehicles\|gains\|camera\)/#$CONFDIR/\1/#g" \
        -e "s#^log: .*#log: {dir: $STATEDIR/flights}#" \
        "$SRC/mission_configs/flight/odroid.yaml" > "$CONFDIR/offboard.yaml"
    chmod 0640 "$CONFDIR/offboard.yaml"
  fi
fi
run install -d -m 0750 "$STATEDIR" "$STATEDIR/flights"

if [ "$SYSTEM" = 1 ]; then
  run install -d -m 0750 /var/log/offboard
  run chown -R offboard:offboard "$STATEDIR" /var/log/offboard
  run chgrp -R offboard "$CONFDIR"
  run install -m 0644 "$SRC/deploy/systemd/offboard.service" /etc/systemd/system/offboard.service
  run sed -i "s#/opt/offboard#$PREFIX#g; s#/etc/offboard#$CONFDIR#g; s#/var/lib/offboard#$STATEDIR#g" \
    /etc/systemd/system/offboard.service
  run install -m 0644 "$SRC/deploy/logrotate/offboard" /etc/logrotate.d/offboard
  run install -m 0644 "$SRC/deploy/udev/90-kinect2.rules" /etc/udev/rules.d/90-kinect2.rules
  run udevadm control --reload-rules
  run systemctl daemon-reload
  echo "offboard: installed. Start a flight with: sudo systemctl start offboard"
  echo "          follow it with: journalctl -u offboard -f"
fi
echo "offboard: done ($PLATFORM)"

#!/usr/bin/env bash
# Installs the system libraries taskpose needs, when missing (Debian/Ubuntu, as root).
#   libusb-1.0-0   Open3D imports it
#   libegl1, libegl-mesa0, libgl1-mesa-dri   headless MuJoCo rendering (MUJOCO_GL=egl)
#   libosmesa6     fallback renderer (MUJOCO_GL=osmesa)
#   libgomp1       OpenMP runtime of Open3D
# Usage: scripts/system-deps.sh [extra Debian packages...]
set -euo pipefail
need=()
# grep without -q reads all of ldconfig's output: -q would close the pipe early and, under
# pipefail, the SIGPIPE of ldconfig would make a present library look missing.
have_lib() { ldconfig -p 2>/dev/null | grep -F "$1" >/dev/null; }
have_lib 'libusb-1.0.so.0' || need+=(libusb-1.0-0)
have_lib 'libEGL.so.1' || need+=(libegl1)
have_lib 'libEGL_mesa.so.0' || need+=(libegl-mesa0 libgl1-mesa-dri)
have_lib 'libOSMesa.so' || need+=(libosmesa6)
have_lib 'libgomp.so.1' || need+=(libgomp1)
for pkg in "$@"; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
[ ${#need[@]} -eq 0 ] && exit 0
if ! command -v apt-get >/dev/null 2>&1; then
  echo "taskpose needs these system packages: ${need[*]} (no apt-get here: install them by hand)" >&2
  exit 1
fi
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
echo "installing system packages: ${need[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null

#!/usr/bin/env bash
# Installs what rigsync needs on Debian 12 (apt packages, the project venv), only what is missing.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
top=$(cd "$here/../.." && pwd)
venv="${VENV:-$top/.venv}"

apt_pkgs=(build-essential cmake pkg-config libserialport-dev libaravis-dev libusb-1.0-0-dev aravis-tools
          libopencv-dev libapriltag-dev libeigen3-dev libgpiod-dev pps-tools libgeographiclib-dev libyaml-cpp-dev
          libsystemd-dev clang clang-format libclang-rt-14-dev gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm
          default-jdk-headless xvfb socat iproute2 util-linux procps)

# a JDK counts as present when javac is already on the machine
if command -v javac >/dev/null 2>&1; then
  keep=(); for p in "${apt_pkgs[@]}"; do [ "$p" = default-jdk-headless ] || keep+=("$p"); done
  apt_pkgs=("${keep[@]}")
fi
. "$here/apt-missing.sh"
apt_install_missing deps "${apt_pkgs[@]}"

req="$top/tools/requirements.txt"
stamp="$venv/.rigsync-deps-$(sha1sum "$req" "$top/tools/constraints.txt" "$top/tools/pyproject.toml" | sha1sum | cut -c1-12)"
if [ ! -f "$stamp" ]; then
  echo "deps: setting up the Python venv in $venv"
  [ -x "$venv/bin/python" ] || python3 -m venv "$venv"
  "$venv/bin/pip" install -q --disable-pip-version-check -r "$req" -c "$top/tools/constraints.txt"
  if [ -L "$top/.venv" ] && [ "$venv" = "$top/.venv" ]; then
    # a venv shared by several checkouts (a symlink): its editable rigsync stays the one its owner installed;
    # this checkout's tools come first through PYTHONPATH=$top/tools
    echo "deps: $top/.venv is shared (a symlink): packages checked, the editable rigsync install left as it is"
  else
    "$venv/bin/pip" install -q --disable-pip-version-check --no-deps --no-build-isolation -e "$top/tools"
    rm -f "$venv"/.rigsync-deps-*
    touch "$stamp"
  fi
fi

#!/usr/bin/env bash
# Installs what `make deb`, `make deb-install-test` and `make appliance-test` need when missing: the package's
# tools (dpkg-dev for dpkg-shlibdeps, lintian, patchelf, file), mmdebstrap (the Debian 12 root), e2fsprogs
# (mkfs.ext4 -d: the disk image without a mount) and qemu-system-x86 (the boot under KVM).
set -euo pipefail
missing=()
for p in dpkg-dev lintian patchelf file mmdebstrap e2fsprogs qemu-system-x86; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "deps-appliance: installing Debian packages: ${missing[*]}"
  sudo_cmd=(); [ "$(id -u)" -eq 0 ] || sudo_cmd=(sudo)
  "${sudo_cmd[@]}" apt-get update -q
  DEBIAN_FRONTEND=noninteractive "${sudo_cmd[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

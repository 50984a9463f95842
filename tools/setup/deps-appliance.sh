#!/usr/bin/env bash
# Installs what `make deb`, `make deb-install-test` and `make appliance-test` need when missing: the package's
# tools (dpkg-dev for dpkg-shlibdeps, lintian, patchelf, file), mmdebstrap (the Debian 12 root), e2fsprogs
# (mkfs.ext4 -d: the disk image without a mount) and qemu-system-x86 (the boot under KVM).
set -euo pipefail
. "$(cd "$(dirname "$0")" && pwd)/apt-missing.sh"
apt_install_missing deps-appliance dpkg-dev lintian patchelf file mmdebstrap e2fsprogs qemu-system-x86

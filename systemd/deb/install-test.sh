#!/usr/bin/env bash
# install-test.sh DEB OUT: installs the package on a clean Debian 12 root (mmdebstrap from the Debian mirror,
# apt resolving the declared dependencies) and checks it there: installed, user and folder made, target enabled,
# the services run (--version), the CLI runs, `rigsync config check` passes on the installed configuration.
set -euo pipefail
deb=$(realpath "$1"); out=$(realpath -m "$2")
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
root=$out/bookworm
rm -rf "$root"; mkdir -p "$out"
command -v mmdebstrap >/dev/null || { echo "install-test: mmdebstrap missing (apt-get install mmdebstrap)" >&2; exit 1; }
t0=$(date +%s)
# the package is copied in and installed by apt inside the root (dpkg there cannot see a path outside it)
mmdebstrap --quiet --variant=apt bookworm "$root" "deb $mirror bookworm main" \
  "deb ${mirror%/debian}/debian-security bookworm-security main" \
  --customize-hook="copy-in $deb /tmp" \
  --customize-hook="chroot \"\$1\" env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends /tmp/$(basename "$deb") > $out/apt.log 2>&1 || { tail -30 $out/apt.log; exit 1; }"
echo "install-test: Debian 12 root with rigsync in $(( $(date +%s) - t0 )) s ($(du -sh "$root" | cut -f1))"
fail=0
check() { if "$@" >"$out/check.log" 2>&1; then echo "  ok   $*"; else echo "  FAIL $*"; sed 's/^/       /' "$out/check.log"; fail=1; fi; }
inroot() { chroot "$root" "$@"; }
check inroot dpkg-query -W -f='${Status} ${Version}\n' rigsync
check inroot sh -c 'dpkg-query -W -f="\${Status}" rigsync | grep -q "install ok installed"'
check inroot getent passwd rigsync
check inroot sh -c 'id -nG rigsync | grep -qw dialout && id -nG rigsync | grep -qw gpio'
check inroot sh -c 'stat -c "%U:%G %a" /var/lib/rigsync/logs | grep -qx "rigsync:rigsync 750"'
check inroot systemctl is-enabled rigsync.target
for s in camera dmu11 estimator pps rovins tags trigger; do check inroot "rigsync-$s" --version; done
check inroot rigsync --help
check inroot rigsync config check
check inroot sh -c 'systemd-analyze verify /usr/lib/systemd/system/rigsync.target /usr/lib/systemd/system/rigsync-*.service 2>&1 | (! grep .)'
[ $fail -eq 0 ] && echo "install-test: ok" || { echo "install-test: FAILED"; exit 1; }

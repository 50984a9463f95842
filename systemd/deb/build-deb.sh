#!/usr/bin/env bash
# build-deb.sh OUT MAKE: the rigsync Debian package from `make install PREFIX=/usr` (OUT/rigsync_VERSION_ARCH.deb),
# its library dependencies from dpkg-shlibdeps, checked by lintian (errors fail the build).
set -euo pipefail
out=$(realpath -m "$1"); make_cmd=${2:-make}
here=$(cd "$(dirname "$0")" && pwd); top=$(cd "$here/../.." && pwd)
version=$(sed -n 's/^version = "\(.*\)"/\1/p' "$top/tools/pyproject.toml")-1
arch=$(dpkg --print-architecture)
stage=$out/rigsync
rm -rf "$stage" && mkdir -p "$stage"
$make_cmd --no-print-directory -C "$top" install DESTDIR="$stage" PREFIX=/usr >/dev/null

# Debian places: udev rules and sysctl settings of a package under /usr/lib; the services' libraries private
mkdir -p "$stage/usr/lib/udev/rules.d" "$stage/usr/lib/sysctl.d"
mv "$stage"/etc/udev/rules.d/*.rules "$stage/usr/lib/udev/rules.d/"
mv "$stage/etc/sysctl.d/rigsync-lcm.conf" "$stage/usr/lib/sysctl.d/"
rmdir "$stage/etc/udev/rules.d" "$stage/etc/udev" "$stage/etc/sysctl.d"
mv "$stage"/usr/lib/liblcm.so.1 "$stage"/usr/lib/librs_time.so "$stage/usr/lib/rigsync/"
for f in "$stage"/usr/bin/rigsync-* "$stage"/usr/lib/rigsync/*.so*; do
  if file -b "$f" | grep -q ELF; then
    patchelf --set-rpath /usr/lib/rigsync "$f"
    strip --strip-unneeded --remove-section=.comment --remove-section=.note "$f"
  fi
done
strip --strip-unneeded "$stage/usr/lib/rigsync/lcm-logger" "$stage"/usr/lib/rigsync/python/lcm/_lcm*.so
find "$stage" -name __pycache__ -prune -exec rm -rf {} +
# the units' @PKGLIBDIR@ already says /usr/lib/rigsync; the CLI finds the types and its package there

doc=$stage/usr/share/doc/rigsync
install -d "$doc"
cat > "$doc/copyright" <<EOC
Format: https://www.debian.org/doc/packaging-manuals/copyright-format/1.0/
Upstream-Name: rigsync
Source: rigsync project

Files: *
Copyright: rigsync authors
License: rigsync
 All rights reserved by the rigsync authors.

Files: usr/lib/rigsync/lcm-logger usr/lib/rigsync/liblcm.so.1 usr/lib/rigsync/python/lcm/* usr/share/rigsync/java/*
Copyright: LCM authors
License: LGPL-2.1
 On Debian systems the full text of the GNU Lesser General Public License version 2.1
 is in /usr/share/common-licenses/LGPL-2.1.
EOC
printf 'rigsync (%s) unstable; urgency=medium\n\n  * Package of make install PREFIX=/usr.\n\n -- rigsync maintainers <rigsync@example.org>  %s\n' \
  "$version" "$(date -R -d @${SOURCE_DATE_EPOCH:-$(git -C "$top" log -1 --format=%ct)})" | gzip -9n > "$doc/changelog.Debian.gz"

# dependencies: the shared libraries the binaries need (dpkg-shlibdeps), and what the scripts run
work=$out/shlibs && rm -rf "$work" && mkdir -p "$work/debian"
printf 'Source: rigsync\n\nPackage: rigsync\nArchitecture: any\n' > "$work/debian/control"
elves=$(find "$stage/usr" -type f -exec sh -c 'file -b "$1" | grep -q "^ELF" && echo "$1"' _ {} \;)
# the private liblcm.so.1 and librs_time.so come with the package (no shlibs file of their own); shellcheck disable=SC2086
shlibs=$(cd "$work" && dpkg-shlibdeps -O --ignore-missing-info -l"$stage/usr/lib/rigsync" $elves | sed -n 's/^shlibs:Depends=//p')
[ -n "$shlibs" ] || { echo "deb: dpkg-shlibdeps found no dependencies" >&2; exit 1; }
size=$(du -sk --exclude=DEBIAN "$stage" | cut -f1)
install -d "$stage/DEBIAN"
cat > "$stage/DEBIAN/control" <<EOC
Package: rigsync
Version: $version
Architecture: $arch
Maintainer: rigsync maintainers <rigsync@example.org>
Installed-Size: $size
Depends: $shlibs, python3 (>= 3.11), python3-numpy, python3-yaml, iproute2, systemd (>= 247), adduser
Recommends: default-jre-headless | java-runtime-headless, python3-matplotlib, python3-opencv, python3-pil, python3-tqdm
Section: science
Priority: optional
Homepage: https://github.com/lcm-proj/lcm
Description: synchronised sensor data-logger appliance
 rigsync records a rig of sensors (DMU-11 IMU, Rovins INS, GigE camera, GNSS
 PPS, a trigger board) on one GPS time base over LCM, with an EKF estimator,
 AprilTag fixes, an unattended recorder with a disk guard and a read-only
 status page. The services run as systemd units under rigsync.target.
EOC
find "$stage/etc" -type f | sed "s|^$stage||" | sort > "$stage/DEBIAN/conffiles"
install -m 755 "$here/postinst" "$here/prerm" "$here/postrm" "$stage/DEBIAN/"
deb=$out/rigsync_${version}_${arch}.deb
dpkg-deb --root-owner-group -Zxz --build "$stage" "$deb" >/dev/null
echo "deb: $deb ($(du -h "$deb" | cut -f1))"
echo "Depends: $shlibs"
if ! command -v lintian >/dev/null; then
  echo "deb: lintian missing (apt-get install lintian)" >&2; exit 1
fi
lintian --fail-on error --suppress-tags-from-file "$here/lintian-overrides.txt" "$deb" | tee "$out/lintian.txt"
echo "lintian: $(grep -c '^E:' "$out/lintian.txt" || true) errors, $(grep -c '^W:' "$out/lintian.txt" || true) warnings"

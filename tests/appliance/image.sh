#!/usr/bin/env bash
# image.sh DEB OUT SHIM: the appliance's boot disk for `make appliance-test`, cached in OUT; prints the image folder
# (root.img, vmlinuz, initrd.img) on its last line.
#
# Two layers, each cached under a key of its inputs:
#  - OUT/base-KEY/root: a Debian 12 root (mmdebstrap from the Debian mirror) with a kernel, systemd, curl, a Java
#    runtime (lcm-spy) and the package installed by apt (which resolves its declared dependencies). KEY: the
#    package's Depends line, the extra packages and the mirror; a new build of the package with the same
#    dependencies reuses it (about 8 minutes and 500 MB of downloads the first time).
#  - OUT/image-KEY: a copy of that root with this very package installed over it (dpkg -i, as an upgrade), the
#    test's simulated sensors and checks (tests/appliance/guest/; SHIM: the build's librs_pty_shim.so, which
#    lets libserialport open the simulators' ptys), made into an ext4 disk image without any
#    mount (mkfs.ext4 -d). KEY: the package's checksum, guest/ and this script. Only the newest image is kept.
set -euo pipefail
deb=$(realpath "$1"); out=$(realpath -m "$2"); shim=$(realpath "$3")
here=$(cd "$(dirname "$0")" && pwd); top=$(cd "$here/../.." && pwd)
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
say() { echo "appliance-image: $*" >&2; }
for c in mmdebstrap mkfs.ext4 javac dpkg-deb; do
  command -v $c >/dev/null || { say "$c missing (tools/setup/deps-appliance.sh installs it)"; exit 1; }
done
mkdir -p "$out"

# what the guest needs beyond the package: a kernel and its initramfs, systemd as init, curl (the status page
# check), a Java runtime (the package only recommends one; lcm-spy's type scan needs it)
extra=linux-image-amd64,initramfs-tools,systemd,systemd-sysv,udev,kmod,procps,curl,openjdk-17-jre-headless
base_key=$( { echo "base 1"; echo "$mirror"; echo "$extra"; dpkg-deb -f "$deb" Depends; } | sha256sum | cut -c1-16)
base=$out/base-$base_key
if [ ! -e "$base/ok" ]; then
  rm -rf "$base"; mkdir -p "$base"
  t0=$(date +%s)
  say "building the Debian 12 base root (mmdebstrap, $extra, the package's dependencies) in $base"
  mmdebstrap --quiet --variant=apt --include="$extra" bookworm "$base/root" "deb $mirror bookworm main" \
    "deb ${mirror%/debian}/debian-security bookworm-security main" \
    --customize-hook="copy-in $deb /tmp" \
    --customize-hook="chroot \"\$1\" env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends /tmp/$(basename "$deb") > $base/apt.log 2>&1 || { tail -30 $base/apt.log; exit 1; }" \
    --customize-hook="rm -f \"\$1\"/tmp/$(basename "$deb")" \
    --customize-hook="chroot \"\$1\" apt-get clean"
  sha256sum "$deb" | cut -d' ' -f1 > "$base/deb.sha256"
  echo "$(( $(date +%s) - t0 ))" > "$base/seconds"
  touch "$base/ok"
  say "base root built in $(cat "$base/seconds") s ($(du -sh "$base/root" | cut -f1))"
  # older bases (other dependencies) are of no more use
  for d in "$out"/base-*; do [ "$d" = "$base" ] || rm -rf "$d"; done
fi

deb_sha=$(sha256sum "$deb" | cut -d' ' -f1)
key=$( { echo "$base_key $deb_sha"; cat "$0"; find "$here/guest" "$top/tests/java/TypeScan.java" "$shim" -type f | sort | xargs sha256sum;
         ls "$top/lcmtypes"; } | sha256sum | cut -c1-16)
img=$out/image-$key
if [ ! -e "$img/ok" ]; then
  t0=$(date +%s)
  rm -rf "$img"; mkdir -p "$img"
  root=$img/root
  cp -a "$base/root" "$root"
  if [ "$deb_sha" != "$(cat "$base/deb.sha256")" ]; then
    # this build of the package over the base's (same dependencies): an upgrade, as on a rig
    cp "$deb" "$root/tmp/rigsync.deb"
    chroot "$root" env DEBIAN_FRONTEND=noninteractive dpkg -i --force-confold /tmp/rigsync.deb > "$img/dpkg.log" 2>&1 ||
      { tail -30 "$img/dpkg.log" >&2; exit 1; }
    rm -f "$root/tmp/rigsync.deb"
  fi
  # the guest's test layer: simulated sensors where udev would name the rig's adapters, the checks, their units
  t=$root/usr/local/lib/rigsync-appliance-test
  install -d "$t"
  install -m 755 "$here/guest/sim" "$here/guest/check" "$here/guest/page" "$t/"
  install -m 644 "$shim" "$t/librs_pty_shim.so"
  for u in dmu11 rovins pps; do
    install -D -m 644 "$here/guest/appliance-pty.conf" "$root/etc/systemd/system/rigsync-$u.service.d/appliance-pty.conf"
  done
  install -m 644 "$here/guest/appliance-sim.service" "$here/guest/appliance-check.service" "$root/etc/systemd/system/"
  # the status page check and the type scan name every rigsync type
  (cd "$top/lcmtypes" && ls ./*.lcm | sed 's|^\./||; s|\.lcm$||') > "$t/types.txt"
  javac -nowarn --release 17 -d "$t" -cp "$root/usr/share/java/rigsync_lcmtypes.jar:$(ls "$root"/usr/share/rigsync/java/lcm.jar)" \
    "$top/tests/java/TypeScan.java"
  # the PPS edges of the GNSS simulator come through a fifo (the only site setting the test changes)
  sed -i 's|^RIGSYNC_PPS_EDGE=.*|RIGSYNC_PPS_EDGE=fifo:/run/rigsync-sim/pps.fifo|' "$root/etc/default/rigsync"
  grep -qx 'RIGSYNC_PPS_EDGE=fifo:/run/rigsync-sim/pps.fifo' "$root/etc/default/rigsync"
  chroot "$root" systemctl enable appliance-sim.service appliance-check.service >/dev/null 2>&1
  chroot "$root" systemctl is-enabled --quiet rigsync.target
  echo "/dev/vda / ext4 rw,errors=remount-ro 0 1" > "$root/etc/fstab"
  echo rigsync-appliance > "$root/etc/hostname"
  cp "$(ls "$root"/boot/vmlinuz-* | sort -V | tail -1)" "$img/vmlinuz"
  cp "$(ls "$root"/boot/initrd.img-* | sort -V | tail -1)" "$img/initrd.img"
  # room for the recorder: its disk guard stops recording below 2048 MB free (the unit's default, kept)
  mb=$(( $(du -sm "$root" | cut -f1) + 3072 ))
  truncate -s "${mb}M" "$img/root.img"
  mkfs.ext4 -q -F -L rigsync-root -d "$root" "$img/root.img"
  rm -rf "$root"
  echo "$(( $(date +%s) - t0 ))" > "$img/seconds"
  touch "$img/ok"
  say "image built in $(cat "$img/seconds") s ($(du -sh "$img/root.img" | cut -f1) used of ${mb} MB)"
  for d in "$out"/image-*; do [ "$d" = "$img" ] || rm -rf "$d"; done
fi
echo "$img"

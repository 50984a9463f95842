#!/usr/bin/env bash
# boot-test.sh DEB OUT SHIM: `make appliance-test`. Boots the appliance (Debian 12, the package installed, the
# simulated sensors attached; tests/appliance/image.sh, cached in OUT) under qemu-system-x86_64 with KVM, its own
# kernel and initramfs, no network device, and prints the guest's checks (tests/appliance/guest/check) from its
# second serial port. Exit 0 only when the guest reports every check passed.
set -euo pipefail
deb=$(realpath "$1"); out=$(realpath -m "$2"); shim=$3
here=$(cd "$(dirname "$0")" && pwd)
t0=$(date +%s)
img=$(bash "$here/image.sh" "$deb" "$out" "$shim" | tail -1)
t_img=$(( $(date +%s) - t0 ))
command -v qemu-system-x86_64 >/dev/null || { echo "appliance-test: qemu-system-x86_64 missing (tools/setup/deps-appliance.sh)" >&2; exit 1; }
# KVM when this machine can run it: /dev/kvm usable and the CPU showing hardware virtualisation (vmx/svm) to this
# kernel. A /dev/kvm without them (a nested guest whose host hides VT-x/AMD-V) starts qemu whose guest never gets
# past the boot loader: then TCG (emulation, several times slower), said in the output. APPLIANCE_ACCEL=kvm|tcg forces.
accel=${APPLIANCE_ACCEL:-}
if [ -z "$accel" ]; then
  if [ -w /dev/kvm ] && grep -qwE 'vmx|svm' /proc/cpuinfo; then accel=kvm; else accel=tcg; fi
fi
case "$accel" in
  kvm) accel_args=(-enable-kvm -cpu host); why="KVM" ;;
  tcg) accel_args=(-accel tcg,thread=multi -cpu max)
       why="TCG: no KVM here ($([ -e /dev/kvm ] && echo "/dev/kvm present but the CPU shows no vmx/svm" || echo "no /dev/kvm"))" ;;
  *) echo "appliance-test: APPLIANCE_ACCEL=$accel: kvm or tcg" >&2; exit 2 ;;
esac
run=$out/run
timeout_s=${APPLIANCE_TIMEOUT:-$([ "$accel" = kvm ] && echo 600 || echo 1500)}
rm -rf "$run"; mkdir -p "$run"
echo "appliance-test: image $img ready in $t_img s; booting ($why, 2 CPUs, 1536 MB, no network; console: $run/console.log)"
t1=$(date +%s)
# snapshot=on: the guest's writes go to a temporary overlay, the cached image stays as built
rc=0
timeout "$timeout_s" qemu-system-x86_64 "${accel_args[@]}" -smp 2 -m 1536 -nographic -monitor none -no-reboot \
  -kernel "$img/vmlinuz" -initrd "$img/initrd.img" \
  -append "console=ttyS0,115200 root=/dev/vda rw rootfstype=ext4 systemd.firstboot=off panic=-1 quiet" \
  -drive "file=$img/root.img,format=raw,if=virtio,snapshot=on" -nic none \
  -serial "file:$run/console.log" -serial "file:$run/check.log" </dev/null >"$run/qemu.log" 2>&1 || rc=$?
t_vm=$(( $(date +%s) - t1 ))
tr -d '\r' < "$run/check.log" > "$run/checks.txt"
cat "$run/checks.txt"
echo "appliance-test: image $t_img s, VM $t_vm s ($accel: boot, checks, power off), total $(( $(date +%s) - t0 )) s; load $(cut -d' ' -f1-3 /proc/loadavg)"
if [ $rc -ne 0 ]; then
  echo "appliance-test: qemu exited $rc$([ $rc -eq 124 ] && echo " (timed out after $timeout_s s)"); last console lines:"
  tail -40 "$run/console.log" | tr -d '\r'; cat "$run/qemu.log"
  exit 1
fi
grep -q '^APPLIANCE: PASS' "$run/checks.txt" || {
  echo "appliance-test: FAILED (console: $run/console.log)"
  grep -q '^APPLIANCE:' "$run/checks.txt" || tail -40 "$run/console.log" | tr -d '\r'
  exit 1
}
echo "appliance-test: ok"

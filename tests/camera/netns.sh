#!/usr/bin/env bash
# Runs a command inside a private network namespace with multicast on loopback (camera tests: no traffic leaves).
# usage: tests/camera/netns.sh CMD [ARGS...]   (needs root or user namespaces; used by tests/integration/test_camera_*.py)
set -euo pipefail
if [ "${RS_NETNS_INSIDE:-}" != 1 ]; then
  exec unshare --net -- env RS_NETNS_INSIDE=1 "$0" "$@"
fi
ip link set lo up
ip link set lo multicast on
ip route add 224.0.0.0/4 dev lo
# net.core.rmem_max/rmem_default are NOT per-namespace on this kernel (read-only in here: EINVAL);
# the host's values apply, so the LCM buffer sizes come from systemd/rigsync-lcm.conf on the host.
exec "$@"

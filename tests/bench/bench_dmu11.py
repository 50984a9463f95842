"""Bench: DMU-11 t_ns error against truth, naive arrival stamp vs rigsync, under the USB-like delay model,
in the same run; and the service's CPU use at 200 Hz."""
import argparse
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools"))

from rigsync.sim import rig  # noqa: E402


def cpu_seconds(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def quant(v):
    a = sorted(abs(x) for x in v)
    q = lambda p: a[min(len(a) - 1, int(p * (len(a) - 1) + 0.5))]
    return q(0.5), q(0.99), a[-1]


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--lcm", default="udpm://239.255.76.67:7790?ttl=0")
    ap.add_argument("--no-realtime", action="store_true", help="do not run simulator and service under SCHED_FIFO")
    a = ap.parse_args()
    out = tempfile.mkdtemp(prefix="rigsync-bench-dmu11-")
    r = rig.Rig(out, a.lcm, ("dmu11",), seed=11, drift_ppm=-42.0, quiet=True, realtime=not a.no_realtime)
    r.start(a.duration)
    svc = next(p for p in r.procs if p.name == "rigsync-dmu11")
    time.sleep(2.0)
    c0, t0 = cpu_seconds(svc.p.pid), time.monotonic()
    r.wait(a.duration - 2.5, progress=False)
    c1, t1 = cpu_seconds(svc.p.pid), time.monotonic()
    r.stop()
    lines, errs = rig.summarise(r.log_path, r.truth)
    e_rs, e_naive = errs["IMU"]
    print(f"== DMU-11 timestamps: {len(e_rs)} samples at 200 Hz, device drift -42 ppm, USB-like delays, "
          f"{'SCHED_FIFO' if r.realtime else 'normal priority'} ==")
    uncal = [e + r.latency_us for e in e_rs]   # the same run without the pty floor taken off (a constant)
    for label, e in (("naive (arrival)", e_naive), ("rigsync t_ns", e_rs),
                     (f"  without the {r.latency_us:.1f} us latency calibration", uncal)):
        m, p99, mx = quant(e)
        print(f"  {label:<16} median {m:9.1f} us  p99 {p99:9.1f} us  max {mx:9.1f} us")
    nm, np99, _ = quant(e_naive)
    rm, rp99, _ = quant(e_rs)
    print(f"  p99 ratio naive/rigsync: {np99 / max(rp99, 1e-9):.0f}x   target p99 < 50 us: "
          f"{'met' if rp99 < 50 else 'NOT met'}")
    print(f"  rigsync-dmu11 CPU at 200 Hz: {100.0 * (c1 - c0) / (t1 - t0):.2f} % of one core")
    return 0


if __name__ == "__main__":
    sys.exit(main())

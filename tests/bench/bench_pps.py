"""Bench: PPS host->GPS mapping error (median/p99/max), naive against rigsync, offline over 30 simulated minutes;
then the end-to-end IMU t_ns error on GPS time with rigsync-pps and rigsync-dmu11 live, in the same run."""
import argparse
import os
import random
import sys
import tempfile

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools"))

from rigsync import timebase  # noqa: E402
from rigsync.sim import pps as pps_sim  # noqa: E402

NS = 1_000_000_000


def quant(v):
    a = sorted(abs(x) for x in v)
    q = lambda p: a[min(len(a) - 1, int(p * (len(a) - 1) + 0.5))]
    return q(0.5), q(0.99), a[-1]


def offline(minutes, seed, rate_ppm=40.0):
    """Edges (1 us jitter, 5 % missing, spurious ones) and NMEA 50..900 ms late; samples at 20 Hz mapped three ways."""
    rng = random.Random(seed)
    gps0 = 1_450_000_000
    model = pps_sim.HostClockModel(10_000 * NS, gps0, rate_ppm, 0.5, 1800.0)
    tb = timebase.Timebase()
    errs = {"naive: NMEA arrival as the second mark": [], "naive: last edge, no rate": [], "rigsync fit": []}
    last_nmea = None   # (gps_s, host ns of arrival)
    last_edge = None   # (gps_s, host ns)
    for k in range(minutes * 60):
        g = gps0 + k
        h = model.host_of_gps_ns(g * NS)
        if rng.random() >= 0.05:
            stamp = int(round(h + rng.gauss(0, 1000)))
            tb.add_edge(stamp, g)
            last_edge = (g, stamp)
        delay = rng.uniform(0.05, 0.9) * NS
        if rng.random() < 0.05:   # a spurious edge, labelled by the latest NMEA as a naive labeller would
            hs = int(h + rng.uniform(0.05, 0.95) * NS)
            tb.add_edge(hs, g)
            if hs > h + delay:
                last_edge = (g, hs)
        for s in range(20):
            ts = h + (s + 0.5) / 20 * NS
            if ts >= h + delay:
                last_nmea = (g, h + delay)
            truth = model.gps_of_host_ns(ts)
            st, t, _ = tb.map(int(ts))
            if st != timebase.LOCKED or last_nmea is None or last_edge is None:
                continue
            errs["rigsync fit"].append((t - truth) / 1e3)
            errs["naive: last edge, no rate"].append((last_edge[0] * NS + (ts - last_edge[1]) - truth) / 1e3)
            naive_ns = last_nmea[0] * NS + (ts - last_nmea[1])
            errs["naive: NMEA arrival as the second mark"].append((naive_ns - truth) / 1e3)
    return errs, tb


def live(duration_s, url):
    from rigsync.sim import rig
    out = tempfile.mkdtemp(prefix="rigsync-bench-pps-")
    r = rig.Rig(out, url, ("pps", "dmu11"), seed=7, drift_ppm=25.0, quiet=True)
    r.start(duration_s)
    r.wait(duration_s, progress=False)
    r.stop()
    lines, errs = rig.summarise(r.log_path, r.truth)
    return errs


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--minutes", type=int, default=30, help="offline simulated minutes (default 30)")
    ap.add_argument("--duration", type=float, default=40.0, help="live seconds (default 40; 0 skips the live run)")
    ap.add_argument("--lcm", default="udpm://239.255.76.67:7721?ttl=0")
    a = ap.parse_args()
    errs, tb = offline(a.minutes, 1)
    print(f"== PPS host->GPS mapping, offline: {a.minutes} min, host +40 ppm with 0.5 ppm wander, 1 us edge "
          f"jitter, 5 % missing and 5 % spurious edges, NMEA 50..900 ms late, samples at 20 Hz ==")
    for label, e in errs.items():
        m, p99, mx = quant(e)
        print(f"  {label:<40} median {m:10.2f} us  p99 {p99:10.2f} us  max {mx:10.2f} us")
    print(f"  fit: rate error {tb.rate_error_ppm:+.3f} ppm, {tb.rejected_edges} edges rejected, "
          f"{tb.missing_edges} missing")
    if a.duration > 0:
        e = live(a.duration, a.lcm)
        if "IMU" not in e:
            print("live run: no IMU errors (did the services start?)")
            return 1
        by_sync = e["IMU_by_sync"]
        _, naive = e["IMU"]
        print(f"== end to end, live: rigsync-pps + rigsync-dmu11, {a.duration:.0f} s, USB-like delays ==")
        for label, v in (("naive (arrival, on GPS)", naive), ("rigsync t_ns, LOCKED", by_sync[1])):
            if v:
                m, p99, mx = quant(v)
                print(f"  {label:<40} median {m:10.1f} us  p99 {p99:10.1f} us  max {mx:10.1f} us")
        if by_sync[1]:
            p99 = quant(by_sync[1])[1]
            one, five, _ = os.getloadavg()
            print(f"  IMU t_ns on GPS time p99 target < 20 us: {'met' if p99 < 20 else 'NOT met'} "
                  f"(load average {one:.2f} {five:.2f}; tests/integration/test_pps_service.py asserts 1 ms)")
        if "PPS" in e and e["PPS"]:
            m, p99, mx = quant(e["PPS"])
            print(f"  {'PPS edges, published GPS time':<40} median {m:10.2f} us  p99 {p99:10.2f} us  max {mx:10.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())

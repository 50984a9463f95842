"""`make soak DURATION=1800`: the whole simulated rig at full rates for DURATION seconds, then one table.

PPS, the DMU-11 at 200 Hz, the Rovins INS, the sync board triggering the camera, the camera at full resolution
with the tag front-end and the estimator, all recorded by lcm-logger (the camera needs a private network
namespace: the soak runs in one when it can, else without the camera, and says so). While it runs, every
process's resident memory, open file descriptors and CPU time are sampled; at the end:

- per channel: what the devices sent (the simulators' truth), what the services published (their last HEALTH)
  and what the log recorded, and the difference;
- per process: CPU (% of one core), RSS and fds half-way (after the warm-up) and at the end, and the RSS slope
  over that second half;
- the IMU's t_ns error on GPS time against the simulator's true instants, under that load.

Exit code 1 when a message was lost, a process died, or RSS/fds grew (not flat).
Usage: python tests/bench/soak.py --duration S [--out DIR] [--sensors LIST]
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time

here = os.path.dirname(os.path.abspath(__file__))
repo = os.path.dirname(os.path.dirname(here))
sys.path.insert(0, os.path.join(repo, "tools"))

from rigsync import netns  # noqa: E402

DEFAULT_SENSORS = "pps,dmu11,rovins,trigger,camera"
# RSS may grow this much after the warm-up (allocator pools, LCM queues filling once) and still be flat
RSS_SLACK_KB = 4096
RSS_SLACK_FRACTION = 0.05
TICK = os.sysconf("SC_CLK_TCK")


def proc_sample(pid: int) -> tuple[int, int, float] | None:
    """(RSS KB, open fds, CPU s) of a live process, None when it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            rss = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
        fds = len(os.listdir(f"/proc/{pid}/fd"))
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        cpu = (int(fields[11]) + int(fields[12])) / TICK      # utime, stime
        return rss, fds, cpu
    except (OSError, StopIteration, ValueError, IndexError):
        return None


def descendants(pid: int) -> list[int]:
    """The process and its children (chrt execs in place; a service has no children of its own)."""
    out = [pid]
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            out += [int(x) for x in f.read().split()]
    except OSError:
        pass
    return out


def count_log(path: str) -> tuple[dict, dict]:
    """Events per channel in the log, and each service's last HEALTH (channel, samples, health messages)."""
    import lcm

    import rigsync
    rigsync.require_types()
    counts, health = {}, {}
    for ev in lcm.EventLog(path, "r"):
        counts[ev.channel] = counts.get(ev.channel, 0) + 1
        if ev.channel == "HEALTH":
            try:
                h = rigsync.health_t.decode(ev.data)
            except ValueError:
                continue
            health[h.service] = {"channel": h.channel, "samples": h.samples, "health_sent": h.header.seq + 1,
                                 "dropped": h.dropped, "extra": dict(zip(h.extra_names, h.extra_values))}
    return counts, health


def truth_counts(truth: dict) -> dict:
    """What each simulated device sent, by channel, from its truth file."""
    out = {}
    if "IMU" in truth and os.path.exists(truth["IMU"]):
        with open(truth["IMU"]) as f:
            out["IMU"] = sum(1 for r in csv.DictReader(f) if r["status"] == "ok")
    if "PPS" in truth and os.path.exists(truth["PPS"]):
        with open(truth["PPS"]) as f:
            out["PPS"] = sum(1 for e in json.load(f)["edges"] if e["sent"])
    if "CAMERA" in truth and os.path.exists(truth["CAMERA"]):
        with open(truth["CAMERA"]) as f:
            out["CAMERA"] = sum(1 for _ in csv.DictReader(f))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=1800.0, help="seconds of simulated rig (default 1800)")
    ap.add_argument("--out", help="folder for the log and process logs (default build/soak/DATE)")
    ap.add_argument("--sensors", default=DEFAULT_SENSORS, help=f"default {DEFAULT_SENSORS}")
    ap.add_argument("--sample-s", type=float, default=5.0, help="process sampling period, s (default 5)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    from rigsync.sim import sensors as registry
    sensors = registry.parse(a.sensors)
    out = os.path.abspath(a.out or os.path.join(repo, "build", "soak", time.strftime("%Y%m%d-%H%M%S")))
    os.makedirs(out, exist_ok=True)
    if any(registry.get(s).needs_netns for s in sensors) and not netns.inside():
        why = netns.available()
        if why is None:
            with netns.socket_buffers(os.path.join(repo, "systemd", "rigsync-lcm.conf")) as note:
                print(f"soak: {note}; running in a private network namespace", flush=True)
                return netns.reexec(extra=("--out", out))
        print(f"soak: no camera ({why})", flush=True)
        sensors = tuple(s for s in sensors if not registry.get(s).needs_netns)
    return soak(a.duration, out, sensors, a.sample_s, a.seed)


def soak(duration: float, out: str, sensors: tuple[str, ...], sample_s: float, seed: int) -> int:
    from rigsync.sim import rig as rigmod
    rig = rigmod.Rig(out, rigmod.DEFAULT_URL, sensors, seed, realtime=True)
    samples: dict[str, list[tuple[float, int, int, float]]] = {}
    died = []
    t0 = time.time()
    try:
        rig.start(duration)
        end = time.time() + duration + 3.0 + rig.pps_lead_s
        next_print = time.time() + 60
        while time.time() < end and any(s.alive() for s in rig.sims):
            now = time.time()
            for p in rig.procs:
                if not p.alive():
                    if p not in rig.sims and p.name not in died:
                        died.append(p.name)
                    continue
                tot = None
                for pid in descendants(p.p.pid):
                    s = proc_sample(pid)
                    if s is not None:
                        tot = s if tot is None else (tot[0] + s[0], tot[1] + s[1], tot[2] + s[2])
                if tot is not None:
                    samples.setdefault(p.name, []).append((now - t0, *tot))
            if now >= next_print:
                print(f"soak: {int(end - now)} s left, load average {os.getloadavg()[0]:.2f}", flush=True)
                next_print += 60
            if died:
                break
            time.sleep(sample_s)
    finally:
        rig.stop()
    wall = time.time() - t0
    load = os.getloadavg()
    counts, health = count_log(rig.log_path)
    lines, errs = rigmod.summarise(rig.log_path, rig.truth)
    sent = truth_counts(rig.truth)
    bad = []

    print(f"\nsoak: {', '.join(sensors)} for {duration:.0f} s ({wall:.0f} s wall), load average "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores; log {rig.log_path} "
          f"({os.path.getsize(rig.log_path) / 1e6:.0f} MB)")
    print(f"\n{'channel':<12} {'service':<18} {'device sent':>11} {'published':>10} {'recorded':>9} {'lost':>6}")
    by_channel = {h["channel"]: (svc, h) for svc, h in health.items() if h["channel"]}
    for ch in sorted(set(counts) | set(by_channel)):
        if ch == "HEALTH":
            continue
        svc, h = by_channel.get(ch, ("-", None))
        pub = h["samples"] if h else None
        rec = counts.get(ch, 0)
        lost = (pub - rec) if pub is not None else None
        dev = sent.get(ch)
        if lost:
            bad.append(f"{ch}: {lost} of {pub} published not recorded")
        print(f"{ch:<12} {svc:<18} {'-' if dev is None else dev:>11} {'-' if pub is None else pub:>10} {rec:>9} "
              f"{'-' if lost is None else lost:>6}")
    hs = sum(h["health_sent"] for h in health.values())
    print(f"{'HEALTH':<12} {'(every service)':<18} {'-':>11} {hs:>10} {counts.get('HEALTH', 0):>9} "
          f"{hs - counts.get('HEALTH', 0):>6}")
    if hs != counts.get("HEALTH", 0):
        bad.append(f"HEALTH: {hs - counts.get('HEALTH', 0)} of {hs} not recorded")
    rx = {svc: h["extra"].get("rx_dropped", 0) for svc, h in health.items() if h["extra"].get("rx_dropped")}
    if rx:
        bad.append(f"receivers lost messages: {rx}")

    print(f"\n{'process':<18} {'CPU %':>6} {'RSS MB mid':>11} {'RSS MB end':>10} {'RSS KB/h':>9} {'fds mid':>8} "
          f"{'fds end':>7} {'flat':>5}")
    for name, ss in samples.items():
        if len(ss) < 3:
            continue
        # after the warm-up (buffer pools and queues fill once): the second half of the run
        warm = [s for s in ss if s[0] >= 0.5 * ss[-1][0]] or ss[-2:]
        a, b = warm[0], warm[-1]
        cpu = 100.0 * (b[3] - a[3]) / max(1e-9, b[0] - a[0])
        # the RSS slope by least squares over the samples after the warm-up, KB per hour
        n = len(warm)
        mt = sum(s[0] for s in warm) / n
        mr = sum(s[1] for s in warm) / n
        den = sum((s[0] - mt) ** 2 for s in warm)
        slope = sum((s[0] - mt) * (s[1] - mr) for s in warm) / den * 3600 if den > 0 else 0.0
        grow = b[1] - a[1]
        flat = grow <= max(RSS_SLACK_KB, RSS_SLACK_FRACTION * a[1]) and b[2] <= a[2]
        if not flat:
            bad.append(f"{name}: RSS {a[1]} -> {b[1]} KB, fds {a[2]} -> {b[2]}")
        print(f"{name:<18} {cpu:6.1f} {a[1] / 1024:11.1f} {b[1] / 1024:10.1f} {slope:9.0f} {a[2]:8d} {b[2]:7d} "
              f"{'yes' if flat else 'NO':>5}")
    if died:
        bad.append(f"died: {', '.join(died)}")

    by_sync = errs.get("IMU_by_sync", {})
    locked = by_sync.get(1, []) if by_sync else []
    if locked:
        q = rigmod._q(locked)
        print(f"\nIMU t_ns - true GPS time, LOCKED ({len(locked)} samples after the first 2 s): median {q[0]:.1f} us, "
              f"p99 {q[1]:.1f} us, max {q[2]:.1f} us (rigsync-dmu11 with --latency-us "
              f"{rig.latency_us:.1f} from the pty probe)")
    else:
        print("\nIMU t_ns on GPS time: no LOCKED samples (no pps or dmu11 in --sensors?)")
    with open(os.path.join(out, "soak-summary.txt"), "w") as f:
        f.write("\n".join(lines) + "\n")
    if bad:
        print("\nSOAK FAILED: " + "; ".join(bad))
        return 1
    print("\nsoak: nothing lost, memory and descriptors flat")
    return 0


if __name__ == "__main__":
    sys.exit(main())

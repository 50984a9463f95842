"""The simulated rig's ground truth on LCM: TRUTH (truth_t) from the rig's one motion, on the rig time base, at the
DMU-11's true sample instants (200 Hz) when the rig has one (so every POSE has its true state at its own instant).

t_ns is the true GPS time of each instant (the PPS simulator's host clock model, sync LOCKED) when the rig has PPS,
else the host CLOCK_MONOTONIC instant (sync FREE); the messages go out as their instants pass (in small batches).
Usage: python -m rigsync.sim.truth --lcm URL --motion trolley --duration S --start-ns NS [--pps-truth FILE]
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

NS = 1_000_000_000


def messages(m, t_host_ns: np.ndarray, t_start_ns: int, gps_of_host=None) -> list:
    """truth_t messages of the motion m at the host instants t_host_ns (CLOCK_MONOTONIC ns)."""
    import rigsync

    from .logsim import rot_to_quat_wxyz
    t_s = (t_host_ns - t_start_ns) / 1e9
    st = m.state(t_s)
    q = rot_to_quat_wxyz(st["R"])
    view = m.tags_in_view(t_s)
    out = []
    for i, th in enumerate(t_host_ns):
        msg = rigsync.truth_t()
        h = msg.header
        h.t_host_ns = int(th)
        h.t_dev = int(th - t_start_ns)
        if gps_of_host is not None:
            h.t_ns, h.sync = int(gps_of_host(int(th))), 1
        else:
            h.t_ns, h.sync = int(th), 0
        h.t_sigma_ns = 0.0
        msg.p_m = [float(x) for x in st["p"][i]]
        msg.v_m_s = [float(x) for x in st["v"][i]]
        msg.q_site_from_body = [float(x) for x in q[i]]
        msg.w_body_rad_s = [float(x) for x in st["w"][i]]
        msg.a_m_s2 = [float(x) for x in st["a"][i]]
        msg.moving = bool(st["moving"][i])
        msg.tags_in_view = bool(view[i])
        msg.motion = m.name
        out.append(msg)
    return out


def _pps_model(path: str, timeout_s: float = 20.0):
    from . import pps
    end = time.monotonic() + timeout_s
    while not os.path.exists(path):
        if time.monotonic() > end:
            raise RuntimeError(f"no PPS truth {path}")
        time.sleep(0.05)
    model, _ = pps.load_truth(path)
    return model.gps_of_host_ns_int


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rigsync.sim.truth", description=__doc__)
    p.add_argument("--lcm", required=True, help="LCM URL")
    p.add_argument("--motion", default="trolley", help="rigsync.sim.motion preset (default trolley)")
    p.add_argument("--duration", type=float, required=True, help="seconds of truth from --start-ns")
    p.add_argument("--motion-duration", type=float, help="length of the motion, s (default --duration)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rig", help="rig file of the run (mounting)")
    p.add_argument("--start-ns", type=int, required=True, help="CLOCK_MONOTONIC ns of the motion's start")
    p.add_argument("--pps-truth", help="the PPS simulator's truth file: t_ns on true GPS time")
    p.add_argument("--period-ns", type=float, default=1e7,
                   help="spacing of the true states, ns of CLOCK_MONOTONIC (default 1e7: 100 Hz); the rig gives the "
                        "DMU-11's sample period, so every IMU sample (and the POSE at it) has its true state")
    a = p.parse_args(argv)
    import lcm

    import rigsync

    from . import motion
    rigsync.require_types()
    m = motion.from_args(a.motion, a.motion_duration or a.duration, a.seed, a.rig)
    gps = _pps_model(a.pps_truth) if a.pps_truth else None
    lc = lcm.LCM(a.lcm)
    period = float(a.period_ns)
    n = int(a.duration * NS / period) + 1
    sent, batch_ns = 0, 50_000_000
    # instant k: start + int(k * period), as the DMU-11 simulator spaces its samples; from now on (before the motion
    # starts the rig stands still at its first pose)
    k = int(math.floor((time.clock_gettime_ns(time.CLOCK_MONOTONIC) - a.start_ns) / period)) + 1
    while k < n:
        now = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        due = min(n, int(math.floor((now - a.start_ns) / period)) + 1)
        if due > k:
            ks = np.arange(k, due)
            instants = a.start_ns + np.array([int(j * period) for j in ks], np.int64)
            for msg in messages(m, instants, a.start_ns, gps):
                msg.header.seq = sent
                lc.publish("TRUTH", msg.encode())
                sent += 1
            k = due
        nxt = a.start_ns + int(k * period) + batch_ns
        time.sleep(max(0.0, min(0.5, (nxt - time.clock_gettime_ns(time.CLOCK_MONOTONIC)) / 1e9)))
    print(f"truth-sim: {sent} TRUTH messages", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

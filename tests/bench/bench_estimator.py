"""Estimator figures: offline throughput vs a NumPy total-state EKF (same data, same run), live latency p99,
and the accuracy table of issue 7 (Monte Carlo on simulated logs).

--before BIN also measures another rigsync-estimator (e.g. one built from an older commit) on the same logs,
its runs interleaved with this tree's, and prints both figures; --throughput-only skips latency and accuracy."""
import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(REPO, "tests", "integration"))
sys.path.insert(0, os.path.join(REPO, "tests"))  # rigtest, which the live tests import (conftest puts it there)
ESTIMATOR = os.path.join(REPO, "build", "bin", "rigsync-estimator")
SEEDS = int(os.environ.get("RIGSYNC_BENCH_SEEDS", "20"))


# ---- the study's total-state EKF, straightforwardly in NumPy (16 states: p, v, q, ba, bg) ----

def q_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def q_rot(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def drot_dq(q, f):
    """d(R(q) f)/dq, 3x4."""
    w, x, y, z = q
    fx, fy, fz = f
    return 2 * np.array([
        [w * fx - z * fy + y * fz, x * fx + y * fy + z * fz, -y * fx + x * fy + w * fz, -z * fx - w * fy + x * fz],
        [z * fx + w * fy - x * fz, y * fx - x * fy - w * fz, x * fx + y * fy + z * fz, w * fx - z * fy + y * fz],
        [-y * fx + x * fy + w * fz, z * fx + w * fy - x * fz, -w * fx + z * fy - y * fz, x * fx + y * fy + z * fz]])


class NumpyTotalStateEkf:
    def __init__(self, p0, q0, g=9.8056):
        self.x = np.zeros(16)
        self.x[0:3] = p0
        self.x[6:10] = q0
        self.P = np.diag([1e-4] * 3 + [1e-2] * 3 + [1e-4] * 4 + [1e-4] * 3 + [1e-6] * 3)
        self.g = np.array([0.0, 0.0, -g])
        self.Q = np.diag([0.0] * 3 + [1e-8] * 3 + [1e-10] * 4 + [1e-12] * 3 + [1e-14] * 3)

    def propagate(self, dth, dv, dt):
        x = self.x
        q = x[6:10]
        w = dth / dt - x[13:16]
        f = dv / dt - x[10:13]
        R = q_rot(q)
        a = R @ f + self.g
        x[0:3] += x[3:6] * dt + 0.5 * a * dt * dt
        x[3:6] += a * dt
        wx, wy, wz = w
        omega = 0.5 * np.array([[0, -wx, -wy, -wz], [wx, 0, wz, -wy], [wy, -wz, 0, wx], [wz, wy, -wx, 0]])
        qw, qx, qy, qz = q
        xi = 0.5 * np.array([[-qx, -qy, -qz], [qw, -qz, qy], [qz, qw, -qx], [-qy, qx, qw]])
        qn = q + omega @ q * dt
        x[6:10] = qn / np.linalg.norm(qn)
        F = np.eye(16)
        F[0:3, 3:6] += np.eye(3) * dt
        F[3:6, 6:10] += drot_dq(q, f) * dt
        F[3:6, 10:13] += -R * dt
        F[6:10, 6:10] += omega * dt
        F[6:10, 13:16] += -xi * dt
        self.P = F @ self.P @ F.T + self.Q

    def update(self, r, H, Rm):
        S = H @ self.P @ H.T + Rm
        K = self.P @ H.T @ np.linalg.inv(S)
        self.x += K @ r
        self.x[6:10] /= np.linalg.norm(self.x[6:10])
        self.P = (np.eye(16) - K @ H) @ self.P

    def fix(self, p):
        H = np.zeros((3, 16))
        H[:, 0:3] = np.eye(3)
        self.update(p - self.x[0:3], H, np.eye(3) * 0.015 ** 2)

    def zupt_vertical(self):
        H = np.zeros((1, 16))
        H[0, 5] = 1.0
        self.update(np.array([-self.x[5]]), H, np.eye(1) * 0.25 ** 2)


def numpy_throughput(log, max_imu=3000):
    import lcm
    import rigsync as t
    imu, fixes = [], []
    for e in lcm.EventLog(log, "r"):
        if e.channel == "IMU" and len(imu) < max_imu:
            m = t.imu_t.decode(e.data)
            imu.append((m.header.t_ns, np.array(m.dtheta_rad), np.array(m.dvel_m_s)))
        elif e.channel == "FIX":
            m = t.camera_fix_t.decode(e.data)
            fixes.append((m.header.t_ns, np.array(m.p_body_m), np.array(m.q_site_from_body)))
    f0 = fixes[0]
    ekf = NumpyTotalStateEkf(f0[1], f0[2])
    fi = 1
    t_prev = imu[0][0] - 5_000_000
    c0 = time.process_time()
    for k, (tn, dth, dv) in enumerate(imu):
        ekf.propagate(dth, dv, (tn - t_prev) * 1e-9)
        t_prev = tn
        while fi < len(fixes) and fixes[fi][0] <= tn:   # the study: the fix at the next IMU sample
            ekf.fix(fixes[fi][1])
            fi += 1
        if k % 20 == 0:
            ekf.zupt_vertical()
    cpu = time.process_time() - c0
    return len(imu) / cpu


def pose_difference(log_a, log_b):
    """How far two replays' POSE outputs lie apart, in words."""
    import lcm
    import rigsync as t

    def poses(path):
        return [t.pose_t.decode(e.data) for e in lcm.EventLog(path, "r") if e.channel == "POSE"]
    a, b = poses(log_a), poses(log_b)
    if len(a) != len(b) or any(x.header.t_ns != y.header.t_ns or x.reliable != y.reliable for x, y in zip(a, b)):
        return f"DIFFER: {len(a)} and {len(b)} poses, or their times or reliable flags"
    dp = max(np.abs(np.subtract(x.p_m, y.p_m)).max() for x, y in zip(a, b))
    cov = np.array([x.cov_p_m2 + x.cov_v_m2_s2 + x.cov_att_rad2 for x in a])
    dc = np.abs(cov - np.array([y.cov_p_m2 + y.cov_v_m2_s2 + y.cov_att_rad2 for y in b])).max() / np.abs(cov).max()
    return f"{len(a)} poses, position at most {dp:.2g} m apart, covariances {dc:.2g} of their largest entry"


def cpu_seconds(binary, rig, log, out=None, env=None):
    """CPU seconds of one full replay (reading the log, full covariance, late-fix history; with out, also encoding
    and writing every POSE and INNOVATION)."""
    extra = ["--out", out] if out else []
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run([binary, "--rig", rig, "--replay", log, "--quiet"] + extra, capture_output=True, text=True,
                       env=env)
    assert r.returncode == 0, r.stderr
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def cpp_throughput(rig, log, runs=5, out=None, binaries=(ESTIMATOR,), env=None):
    """The best CPU seconds of runs replays for each binary, their runs interleaved (a load that comes and goes
    then weighs on each alike)."""
    best = [None] * len(binaries)
    for _ in range(runs):
        for i, b in enumerate(binaries):
            cpu = cpu_seconds(b, rig, log, out, env)
            best[i] = cpu if best[i] is None else min(best[i], cpu)
    return best if len(binaries) > 1 else best[0]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", metavar="BIN", help="another rigsync-estimator to measure beside this tree's")
    ap.add_argument("--throughput-only", action="store_true", help="skip the live latency and the accuracy table")
    args = ap.parse_args()
    if not os.path.exists(ESTIMATOR):
        print("rigsync-estimator not built: run make")
        return 1
    if args.before and not os.access(args.before, os.X_OK):
        print(f"--before {args.before}: not an executable")
        return 1
    from rigsync.procs import stop_process
    from rigsync.sim import logsim
    import test_estimator_live as live
    import test_estimator_montecarlo as mc
    d = tempfile.mkdtemp(prefix="rs_bench_est_")
    rig = os.path.join(d, "rig.yaml")
    logsim.write_rig(rig)
    log = os.path.join(d, "walk.lcm")
    duration = 300.0
    logsim.simulate(log, scenario="walk", duration_s=duration, seed=1, truth=False, outages=[(100.0, 105.0)])
    n_imu = int(duration * 200)
    if args.before:
        # this tree against BIN on the same logs, interleaved; both replays' outputs compared
        now_s, before_s = cpp_throughput(rig, log, runs=9, binaries=(ESTIMATOR, args.before))
        ref_s = cpp_throughput(rig, log, runs=3, env=dict(os.environ, RIGSYNC_EKF_ISA="reference"))
        print("offline throughput, this tree against --before (300 s walk, fixes 40-90 ms late, best of 9 "
              "interleaved runs, CPU time including start-up):")
        rows = ((args.before, before_s), (ESTIMATOR, now_s), (ESTIMATOR + " RIGSYNC_EKF_ISA=reference", ref_s))
        for name, sec in rows:
            print(f"  {n_imu / sec:10.0f} IMU samples/s CPU ({n_imu / sec / 200.0:6.0f} x real time)  {name}")
        print(f"  this tree / before: {before_s / now_s:.3f}")
        outs = []
        for b in (args.before, ESTIMATOR):
            outs.append(os.path.join(d, f"cmp_{len(outs)}.lcm"))
            subprocess.run([b, "--rig", rig, "--replay", log, "--quiet", "--out", outs[-1]], check=True)
        print("  outputs: " + pose_difference(*outs))
    cpp_rate = n_imu / cpp_throughput(rig, log)
    # like for like with the NumPy filter: fixes on time (no re-propagation)
    log0 = os.path.join(d, "walk_on_time.lcm")
    logsim.simulate(log0, scenario="walk", duration_s=duration, seed=1, truth=False, outages=[(100.0, 105.0)],
                    latency_s=(0.0, 0.0))
    cpp0_rate = n_imu / cpp_throughput(rig, log0)
    cpp0_out_rate = n_imu / cpp_throughput(rig, log0, runs=3, out=os.path.join(d, "out.lcm"))
    np_rate = numpy_throughput(log0)
    isa = subprocess.run([ESTIMATOR, "--rig", rig, "--replay", log0, "--out", os.path.join(d, "out.lcm")],
                         capture_output=True, text=True).stderr.strip().rsplit("covariance kernel ", 1)[-1].rstrip(")")
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; covariance kernel {isa}")
    print("offline throughput (300 s walk, 15 Hz fixes, 15 states, full covariance; C++ includes reading the log):")
    print(f"  rigsync-estimator, fixes 40-90 ms late (history)  {cpp_rate:10.0f} IMU samples/s CPU "
          f"({cpp_rate / 200.0:6.0f} x real time)")
    print(f"  rigsync-estimator, fixes on time                  {cpp0_rate:10.0f} IMU samples/s CPU "
          f"({cpp0_rate / 200.0:6.0f} x real time)")
    print(f"  rigsync-estimator, fixes on time, with --out      {cpp0_out_rate:10.0f} IMU samples/s CPU "
          f"({cpp0_out_rate / 200.0:6.0f} x real time; every POSE and INNOVATION encoded and written)")
    print(f"  NumPy total-state EKF (study), fixes on time      {np_rate:10.0f} IMU samples/s CPU "
          f"({np_rate / 200.0:6.1f} x real time)")
    print(f"  ratio on the same data                            {cpp0_rate / np_rate:10.0f} x  "
          f"(late fixes: {cpp_rate / np_rate:.0f} x; with --out: {cpp0_out_rate / np_rate:.0f} x; "
          f"aim >= 100 x and >= 2000 x real time)")
    if args.throughput_only:
        return 0

    # live latency: IMU message -> its POSE, udpm loopback
    llog = os.path.join(d, "live.lcm")
    logsim.simulate(llog, scenario="walk", duration_s=10.0, seed=3, truth=False)
    p = live.start_service(rig)
    try:
        sent, got, _, _ = live.replay_live(llog, live.URL, speed=1.0)
    finally:
        stop_process(p)
    lat = np.array([(got[t][0] - sent[t]) * 1e-6 for t in sent if t in got])
    print(f"live latency IMU -> POSE over udpm loopback ({len(lat)} samples): p50 {np.percentile(lat, 50):.3f} ms, "
          f"p99 {np.percentile(lat, 99):.3f} ms, max {lat.max():.3f} ms")

    # accuracy table (Monte Carlo, same scenarios as the tests)
    mc.SEEDS = list(range(SEEDS))
    jobs = []
    mc.write_rigs(d)
    for s in mc.SEEDS:
        jobs += [("walk", s, mc.WALK, d), ("walk_outliers", s, dict(mc.WALK, outlier_fraction=0.05), d),
                 ("trolley", s, mc.TROLLEY, d), ("walk_long", s, mc.WALK_LONG, d)]
    res = {}
    for j in jobs:
        name, seed, meta, c, innov = mc.run_case(j)
        res.setdefault(name, {})[seed] = (meta, c, innov)
    h = mc.horiz
    ends = np.array([h(c)[np.searchsorted(c["t_s"], 30.0) - 1] for _, c, _ in res["walk"].values()])
    back = np.array([h(c)[c["t_s"] >= 32.0].max() for _, c, _ in res["walk"].values()])
    trol = np.array([h(c).max() for _, c, _ in res["trolley"].values()])
    sq_o = np.concatenate([h(c) ** 2 for _, c, _ in res["walk_outliers"].values()])
    sq_c = np.concatenate([h(c) ** 2 for _, c, _ in res["walk"].values()])
    n_out = sum(sum(m["fix_outlier"]) for m, _, _ in res["walk_outliers"].values())
    acc_out = sum(1 for m, _, inn in res["walk_outliers"].values()
                  for tn, a, _ in inn if a and tn in {t for t, o in zip(m["fix_t_ns"], m["fix_outlier"]) if o})
    over = sum(int((h(c) > mc.TOL_M).sum()) for r in res.values() for _, c, _ in r.values())
    miss = sum(int(((h(c) > mc.TOL_M) & c["reliable"]).sum()) for r in res.values() for _, c, _ in r.values())
    print(f"accuracy ({SEEDS} seeds)                                  measured          bound")
    print(f"  walk, end of 5 s outage, 95th pct horizontal     {np.percentile(ends, 95):8.3f} m        <= 0.25 m")
    print(f"  walk, worst from 2 s after fixes return          {back.max():8.3f} m        <= 0.05 m")
    print(f"  trolley 0.3 Hz, worst horizontal                 {trol.max():8.3f} m        <= 0.25 m")
    print(f"  outliers 1.7 m: accepted / injected              {acc_out:4d} / {n_out:<4d}       0")
    ratio = np.sqrt(sq_o.mean() / sq_c.mean())
    print(f"  outliers: RMS ratio to the clean run             {ratio:8.3f}          within 1 +- 0.10")
    print(f"  reliable flag misses (poses beyond 0.25 m)       {miss:4d} of {over:<6d}     0")
    for name in ("walk", "trolley"):
        vals = []
        for _, c, _ in res[name].values():
            e, P = c["err"][:, :2], c["cov_p"][:, :2, :2]
            keep = c["t_s"] >= 3.0
            vals.append(np.einsum("ni,nij,nj->n", e, np.linalg.inv(P), e)[keep].mean())
        M = len(vals)
        lo, hi = mc.chi2_quantile(0.025, 2 * M) / M, mc.chi2_quantile(0.975, 2 * M) / M
        print(f"  ANEES horizontal (2 dof), {name:8s}               {np.mean(vals):8.2f}          [{lo:.2f}, {hi:.2f}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Integration: DMU-11 simulator -> pty -> rigsync-dmu11 (real libserialport) -> LCM udpm loopback -> subscribers."""
import math
import time

import lcm

import rigsync
from rigsync import paths
from rigtest import Collector, lcm_url, python_module, quantiles, read_truth, start, stop, wait_path

PORT = 7700
URL = lcm_url(PORT)
# A correctness bound on the t_ns error, met by a correct service on a loaded 2-core machine (a few hundred us
# there; tens of us quiet: `make bench` prints the figures against their targets). It still fails on what a wrong
# service does: the 1.5 ms of wire time not taken off, a sample miscounted (5 ms), an arrival stamp (ms), a
# clock not re-learnt after a reset (seconds).
T_NS_P99_BOUND_US = 1000.0


def run_rig(tmp_path, duration, sim_args=(), logger=False, service_after_s=None):
    """Runs simulator + service (+ lcm-logger) for `duration` s; returns (imu msgs, health msgs, truth, log path).
    service_after_s: the service starts that long after the first sample (the frames before wait in the pty)."""
    link = str(tmp_path / "dmu11")
    truth = str(tmp_path / "truth.csv")
    col = Collector(URL, {"IMU": rigsync.imu_t, "HEALTH": rigsync.health_t})
    logfile = str(tmp_path / "rig.lcm")
    procs = []
    try:
        if logger:
            procs.append(start([paths.lcm_logger(), "--quiet", f"--lcm-url={URL}", "--channel=IMU|HEALTH",
                                logfile], log=str(tmp_path / "logger.log")))
        start_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC) + 1_500_000_000
        sim = start(python_module("rigsync.sim.dmu11", "--link", link, "--truth", truth, "--duration",
                                  str(duration), "--start-ns", str(start_ns), *sim_args),
                    log=str(tmp_path / "sim.log"))
        procs.append(sim)
        assert wait_path(link), "simulator did not create its pty link"
        if service_after_s is not None:
            time.sleep(max(0.0, (start_ns - time.clock_gettime_ns(time.CLOCK_MONOTONIC)) / 1e9 + service_after_s))
        svc = start([paths.service("rigsync-dmu11"), "--port", link, "--lcm", URL],
                    log=str(tmp_path / "service.log"), preload_shim=True)
        procs.append(svc)
        sim.wait(timeout=duration + 30)
        time.sleep(0.5)
        assert svc.poll() is None, "service died: " + open(tmp_path / "service.log").read()
        assert stop(svc) == 0, "service did not exit cleanly on SIGTERM"
        time.sleep(0.3)
    finally:
        for p in procs:
            stop(p, timeout=3)
        col.close()
    return col.get("IMU"), [h for h in col.get("HEALTH") if h.service == "rigsync-dmu11"], read_truth(truth), logfile


def errors_us(imu, truth, skip_s=2.0):
    by_k = {int(r["k"]): r for r in truth}
    first = imu[0]
    k0 = next(int(r["k"]) for r in truth if r["status"] != "unplugged" and int(r["counter"]) == first.counter)
    errs = []
    for m in imu:
        r = by_k[m.header.t_dev - first.header.t_dev + k0]
        if int(r["k"]) >= skip_s * 200:
            errs.append((m.header.t_ns - int(r["t_sample_ns"])) / 1e3)
    return errs


def test_dmu11_every_sample_arrives_once_in_order_with_exact_values(tmp_path):
    imu, health, truth, logfile = run_rig(tmp_path, 6.0, logger=True)
    assert len(truth) == 1200
    assert len(imu) == len(truth), f"{len(imu)} of {len(truth)} samples arrived"
    assert [m.header.seq for m in imu] == list(range(len(imu)))
    assert [m.counter for m in imu] == [int(r["counter"]) for r in truth]
    assert [m.header.t_dev for m in imu] == list(range(len(imu)))
    for m, r in zip(imu, truth):
        want_gyro = [math.radians(float(r[f"rate_{a}_dps"])) for a in "xyz"]
        want_acc = [float(r[f"accel_{a}_g"]) * 9.80665 for a in "xyz"]
        assert list(m.gyro_rad_s) == want_gyro
        assert list(m.accel_m_s2) == want_acc
        assert m.header.sync == 0
    # t_ns is the sample instant on the host base: within tens of us of the truth once the envelope has formed
    med, p99, mx = quantiles([abs(e) for e in errors_us(imu, truth)])
    print(f"t_ns error vs truth: median {med:.1f} us, p99 {p99:.1f} us, max {mx:.1f} us")
    assert p99 < T_NS_P99_BOUND_US, f"p99 {p99:.1f} us"
    # the naive stamp (arrival) is milliseconds off under the USB-like delays
    naive = [(m.header.t_host_ns - int(r["t_sample_ns"])) / 1e3 for m, r in zip(imu, truth)]
    assert quantiles(naive)[1] > 5000.0
    # the Python binding runs the very same C time core: it reproduces the service's online t_ns exactly
    from rigsync import clock
    wire_ns = 68 * 10 * 1_000_000_000 // 460800
    online = clock.causal_map([m.header.t_dev for m in imu], [m.header.t_host_ns for m in imu], 5_000_000)
    assert list(online - wire_ns) == [m.header.t_ns for m in imu]
    # and the two-sided offline re-fit is at least as good, also in the first seconds
    offline = clock.two_sided_map([m.header.t_dev for m in imu], [m.header.t_host_ns for m in imu], 5_000_000)
    off_err = sorted(abs(o - wire_ns - int(r["t_sample_ns"])) / 1e3 for o, r in zip(offline, truth))
    on_err = sorted(abs(m.header.t_ns - int(r["t_sample_ns"])) / 1e3 for m, r in zip(imu, truth))
    print(f"whole run p99: online {on_err[int(0.99 * len(on_err))]:.1f} us, "
          f"offline {off_err[int(0.99 * len(off_err))]:.1f} us")
    assert off_err[int(0.99 * len(off_err))] <= on_err[int(0.99 * len(on_err))] + 5.0
    assert off_err[-1] < 300.0
    assert health and health[-1].samples == len(imu)
    assert health[-1].checksum_errors == 0 and health[-1].dropped == 0
    # lcm-logger recorded the stream and lcm.EventLog reads it back
    log = lcm.EventLog(logfile, "r")
    logged = [rigsync.imu_t.decode(e.data) for e in log if e.channel == "IMU"]
    assert len(logged) == len(imu)
    assert [m.header.t_ns for m in logged] == [m.header.t_ns for m in imu]


def test_dmu11_corrupted_frames_are_counted_good_ones_kept(tmp_path):
    imu, health, truth, _ = run_rig(tmp_path, 5.0, ("--corrupt-rate", "0.05", "--seed", "3"))
    good = [r for r in truth if r["status"] in ("ok", "garbage_before")]
    bad = [r for r in truth if r["status"] in ("flipped", "truncated")]
    assert bad, "the simulator corrupted nothing"
    got = [m.counter for m in imu]
    assert got == [int(r["counter"]) for r in good], "a good frame was lost or a bad one published"
    h = health[-1]
    assert h.checksum_errors >= len(bad)
    assert h.dropped == len(bad)
    assert h.samples == len(good)
    assert h.resyncs > 0


def test_dmu11_service_reconnects_after_unplug_and_resumes(tmp_path):
    imu, health, truth, _ = run_rig(tmp_path, 7.0, ("--unplug-at", "2.5", "--unplug-for", "1.5"))
    log = open(tmp_path / "service.log").read()
    assert "vanished" in log and "is back" in log, log
    assert health[-1].reconnects == 1
    unplugged = [r for r in truth if r["status"] == "unplugged"]
    assert len(unplugged) >= 250
    after = [int(r["counter"]) for r in truth if int(r["k"]) > int(unplugged[-1]["k"])]
    got = [m.counter for m in imu]
    # every sample sent after the cable came back arrived, in order
    assert got[-len(after):] == after
    # the gap shows up as dropped samples, and t_dev kept counting through it
    assert health[-1].dropped >= len(unplugged)
    tdev = [m.header.t_dev for m in imu]
    assert all(b > a for a, b in zip(tdev, tdev[1:]))
    assert tdev[-1] - tdev[0] == len(truth) - 1 - next(int(r["k"]) for r in truth if r["status"] == "ok")


def test_dmu11_device_reset_and_counter_wrap_keep_t_dev_monotonic_and_t_ns_right(tmp_path):
    # the counter starts just below the wrap and the device restarts it from 0 at 3.5 s
    imu, health, truth, _ = run_rig(tmp_path, 7.0, ("--start-counter", "65000", "--reset-at", "3.5"))
    assert len(imu) == len(truth)
    assert [m.counter for m in imu] == [int(r["counter"]) for r in truth]
    assert any(m.counter == 0 for m in imu[:800]), "the counter did not wrap"
    tdev = [m.header.t_dev for m in imu]
    assert all(b > a for a, b in zip(tdev, tdev[1:])), "t_dev went back at the wrap or the reset"
    assert "device reset" in open(tmp_path / "service.log").read()
    # after the reset the clock is learnt again: t_ns is back on the sample instants 2 s later (tens of us quiet,
    # `make bench` prints that figure; here the bound a loaded machine meets and a clock not re-learnt does not)
    errs = [(m.header.t_ns - int(r["t_sample_ns"])) / 1e3 for m, r in zip(imu, truth) if int(r["k"]) >= 1100]
    med, p99, _ = quantiles([abs(e) for e in errs])
    print(f"t_ns error 2 s after the reset: median {med:.1f} us, p99 {p99:.1f} us")
    assert p99 < T_NS_P99_BOUND_US, f"p99 {p99:.1f} us after the reset"
    assert health[-1].dropped == 0


def test_dmu11_at_twice_its_rate_is_a_diagnosed_fault_and_does_not_poison_the_clock(tmp_path):
    # from 3 s to 5 s the device sends 400 frames a second, one count each: a rate the DMU-11 cannot have
    imu, health, truth, _ = run_rig(tmp_path, 12.0, ("--rate-x", "2", "--rate-x-at", "3", "--rate-x-for", "2"))
    log = open(tmp_path / "service.log").read()
    assert health[-1].samples == len(truth) and health[-1].dropped == 0, (health[-1].samples, log)
    extras = [dict(zip(h.extra_names, h.extra_values)) for h in health]
    assert extras[-1].get("rate_faults") == 1, (extras[-1], log)
    assert any(e.get("rate_fault_now") == 1 and e.get("rate_x1000", 0) > 1600 for e in extras), extras
    assert extras[-1].get("rate_fault_now") == 0, extras[-1]
    assert "counts faster than it can" in log and "re-learning its clock" in log, log
    t0 = int(truth[0]["t_sample_ns"])
    by_k = {int(r["k"]): r for r in truth}
    first = imu[0]
    k0 = next(int(r["k"]) for r in truth if int(r["counter"]) == first.counter)
    rows = [(m, by_k[m.header.t_dev - first.header.t_dev + k0]) for m in imu]   # the collector may miss a few
    assert all(m.counter == int(r["counter"]) for m, r in rows)
    by_s = [((int(r["t_sample_ns"]) - t0) / 1e9, (m.header.t_ns - int(r["t_sample_ns"])) / 1e3, m.header.t_sigma_ns)
            for m, r in rows]
    # once diagnosed (within tens of ms) the fault's samples are stamped on arrival and say so in t_sigma_ns
    during = [abs(e) for s, e, sg in by_s if 3.1 <= s < 5.0]
    assert all(sg >= 10e6 for s, e, sg in by_s if 3.1 <= s < 5.0)
    assert all(sg < 10e6 for s, e, sg in by_s if s >= 10.0)
    # the clock model was not dragged by it: 5 s after the rate came back t_ns is on the sample instants again
    # (before: 5.7 ms off 6 s after)
    after = [abs(e) for s, e, _ in by_s if s >= 10.0]
    med, p99, mx = quantiles(after)
    med_during = quantiles(during)[0]
    print(f"during the fault median {med_during:.0f} us, max {max(during):.0f} us (the host's delivery); "
          f"5 s after it: median {med:.1f} us, p99 {p99:.1f} us")
    assert med_during < 20_000, f"median error {med_during:.0f} us during the fault"
    assert p99 < T_NS_P99_BOUND_US, f"p99 {p99:.1f} us 5 s after the fault"


def test_dmu11_frames_buffered_before_start_get_their_own_instants(tmp_path):
    # the service starts 0.15 s after the device: ~30 frames wait in the pty and arrive in one read
    imu, health, truth, _ = run_rig(tmp_path, 3.0, ("--delay", "none"), service_after_s=0.15)
    by_k = {int(r["k"]): r for r in truth}
    first = imu[0]
    k0 = next(int(r["k"]) for r in truth if int(r["counter"]) == first.counter)
    burst = [m for m in imu if m.header.t_host_ns == first.header.t_host_ns]
    assert len(burst) >= 10, f"only {len(burst)} frames in the first read: none waited"
    errs_ms = [(m.header.t_ns - int(by_k[m.header.t_dev - first.header.t_dev + k0]["t_sample_ns"])) / 1e6
               for m in burst]
    print(f"{len(burst)} frames in the first read; their t_ns errors {min(errs_ms):.2f}..{max(errs_ms):.2f} ms")
    # before: every frame of that read got the read's time, errors growing with each frame's wait (up to 156 ms
    # here for 31 frames). After: each is stamped from the newest frame of the read by the device's counter, so
    # all share only the newest frame's own wait (which no stamp made at that read can know)
    assert len({m.header.t_ns for m in burst}) == len(burst), "frames of one read share a t_ns"
    steps = [b.header.t_ns - a.header.t_ns for a, b in zip(burst, burst[1:])]
    assert all(abs(d - 5_000_000) < 100_000 for d in steps), steps
    assert max(errs_ms) - min(errs_ms) < 1.0, errs_ms
    assert max(abs(e) for e in errs_ms) < 50.0, errs_ms


def test_dmu11_frames_lost_in_a_stall_are_counted_and_the_burst_keeps_its_instants(tmp_path):
    # a 2.3 s host stall (beyond the 2 s allowance): the adapter's FIFO keeps the first 32 frames of it (one burst
    # when the host reads again), the next 428 are lost. Before: "device reset?" (twice), dropped 0, the clock
    # re-learnt from the late burst
    imu, health, truth, _ = run_rig(tmp_path, 5.5, ("--stall-at", "2.5", "--stall-for", "2.3", "--fifo-frames", "32",
                                                    "--drift-ppm", "-17"))
    log = open(tmp_path / "service.log").read()
    lost = sum(1 for r in truth if r["status"] == "fifo_lost")
    assert lost == 428, lost
    assert "device reset" not in log, log
    assert health[-1].dropped == lost, (health[-1].dropped, log)
    assert health[-1].samples == len(truth) - lost
    by_k = {int(r["k"]): r for r in truth}
    first = imu[0]
    k0 = next(int(r["k"]) for r in truth if int(r["counter"]) == first.counter)
    rows = [(m, by_k[m.header.t_dev - first.header.t_dev + k0]) for m in imu]
    assert all(m.counter == int(r["counter"]) and r["status"] == "ok" for m, r in rows)
    burst = [(m.header.t_ns - int(r["t_sample_ns"])) / 1e3 for m, r in rows if 2.5 <= int(r["k"]) / 200 < 4.8]
    rest = [abs(m.header.t_ns - int(r["t_sample_ns"])) / 1e3 for m, r in rows if int(r["k"]) >= 400]
    med, p99, mx = quantiles(rest)
    print(f"burst of {len(burst)} frames: t_ns errors {min(burst):.0f}..{max(burst):.0f} us; all after 2 s: "
          f"median {med:.1f} us, p99 {p99:.1f} us, max {mx:.0f} us")
    assert 32 <= len(burst) <= 33, len(burst)   # the FIFO's 32, and the frame just before the stall
    assert max(abs(e) for e in burst) < T_NS_P99_BOUND_US, burst
    assert p99 < T_NS_P99_BOUND_US


def sigma_coverage(imu, truth):
    """(error us, stated t_sigma_ns us) of every sample"""
    by_k = {int(r["k"]): r for r in truth}
    first = imu[0]
    k0 = next(int(r["k"]) for r in truth if int(r["counter"]) == first.counter)
    rows = [(m, by_k[m.header.t_dev - first.header.t_dev + k0]) for m in imu]
    return [((m.header.t_ns - int(r["t_sample_ns"])) / 1e3, m.header.t_sigma_ns / 1e3, int(r["k"])) for m, r in rows]


def test_dmu11_t_sigma_ns_covers_the_real_error_with_the_uncalibrated_delivery_floor(tmp_path):
    # no --latency-us: the pty's delivery floor stays in every t_ns, and t_sigma_ns must say so (before: 0 on the
    # host base, 180-238 ns LOCKED, against ~100 us real); the frames of the first reads too
    imu, health, truth, _ = run_rig(tmp_path, 5.0, service_after_s=0.1)
    rows = sigma_coverage(imu, truth)
    z = sorted(abs(e) / s if s > 0 else float("inf") for e, s, _ in rows)
    worst = z[int(0.99 * (len(z) - 1))]
    settled = [s for e, s, k in rows if k >= 400]
    med_sigma = quantiles(settled)[0]
    med_err, p99_err, _ = quantiles([abs(e) for e, s, k in rows if k >= 400])
    print(f"error median {med_err:.1f} us, p99 {p99_err:.1f} us; stated sigma median {med_sigma:.1f} us; "
          f"p99 of |error| / sigma {worst:.2f}")
    bad = sorted(((abs(e) / s if s > 0 else float("inf"), k, e, s) for e, s, k in rows), reverse=True)[:8]
    assert worst <= 3.0, (f"p99 of |t_ns error| / t_sigma_ns is {worst:.2f}: the stated sigma does not cover it; "
                          f"worst (ratio, k, error us, sigma us): {bad}")
    # and it is still a useful figure once the envelope has formed: the floor's 150 us and the envelope's own
    assert 150.0 <= med_sigma < 400.0, med_sigma
    x = dict(zip(health[-1].extra_names, health[-1].extra_values))
    assert x["latency_calibrated"] == 0 and x["latency_sigma_ns"] == 150_000 and x["latency_ns"] == 0, x


def test_dmu11_service_rejects_bad_arguments_with_clear_errors(tmp_path):
    import subprocess
    exe = paths.service("rigsync-dmu11")
    r = subprocess.run([exe, "--baud", "fast", "--port", "/dev/null"], capture_output=True, text=True)
    assert r.returncode == 2 and "--baud" in r.stderr and "fast" in r.stderr
    r = subprocess.run([exe], capture_output=True, text=True)
    assert r.returncode == 2 and "--port" in r.stderr
    r = subprocess.run([exe, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "--lcm URL" in r.stdout and "460800" in r.stdout
    r = subprocess.run([exe, "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("rigsync-dmu11 ")

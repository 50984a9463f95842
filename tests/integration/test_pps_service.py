"""Integration: PPS + NMEA simulator -> fifo edge source and pty -> rigsync-pps -> PPS on udpm loopback, and with
the DMU-11 simulator and rigsync-dmu11: IMU t_ns on GPS time against the true GPS instant of every sample."""
import json
import os
import socket
import struct
import time

import pytest

import rigsync
from rigsync import paths, timebase
from rigsync.sim import pps as pps_sim
from rigtest import Collector, lcm_url, python_module, quantiles, read_truth, start, stop, wait_path

PORT = 7720
URL = lcm_url(PORT)
LOCKED = 1


def start_pps(tmp_path, duration, start_ns, sim_args=(), svc_args=()):
    fifo, link, truth = str(tmp_path / "pps.fifo"), str(tmp_path / "gnss"), str(tmp_path / "pps_truth.json")
    sim = start(python_module("rigsync.sim.pps", "--fifo", fifo, "--link", link, "--truth", truth,
                              "--duration", str(duration), "--start-ns", str(start_ns), *sim_args),
                log=str(tmp_path / "pps_sim.log"))
    assert wait_path(link), "PPS simulator did not create its pty link: " + open(tmp_path / "pps_sim.log").read()
    svc = start([paths.service("rigsync-pps"), "--edge", "fifo:" + fifo, "--nmea", link, "--lcm", URL, *svc_args],
                log=str(tmp_path / "pps_service.log"), preload_shim=True)
    return sim, svc, truth


def check_labels(pps, truth):
    """Every published edge that carries a label carries the right one; returns (labelled, real, spurious)."""
    by_stamp = {e["stamp_ns"]: e for e in truth["edges"] if e["sent"]}
    labelled = real = spurious = 0
    for m in pps:
        e = by_stamp.get(m.edge_host_ns)
        if e is None:
            spurious += 1
            assert m.gps_s == -1 or m.state != LOCKED or m.residual_ns > 1e5, f"spurious edge labelled {m.gps_s}"
            continue
        real += 1
        if m.gps_s >= 0:
            labelled += 1
            assert m.gps_s == e["gps_s"], f"edge {e['k']} labelled {m.gps_s}, is {e['gps_s']}"
    return labelled, real, spurious


def test_pps_service_labels_every_edge_right_and_locks(tmp_path):
    col = Collector(URL, {"PPS": rigsync.pps_t, "HEALTH": rigsync.health_t})
    duration = 22
    start_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC) + 1_000_000_000
    # a stand-in for chrony's SOCK refclock
    chrony_path = str(tmp_path / "chrony.sock")
    chrony = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    chrony.bind(chrony_path)
    chrony.setblocking(False)
    sim, svc, truth_path = start_pps(tmp_path, duration, start_ns,
                                     ("--rate-ppm", "-45", "--spurious-per-s", "0.15", "--missing-edges", "0.05",
                                      "--nmea-delay-ms", "50", "900", "--bad-checksum", "0.1", "--seed", "3",
                                      "--nmea-gap", "12", "15"), ("--chrony-sock", chrony_path))
    try:
        sim.wait(timeout=duration + 20)
        time.sleep(0.3)
        assert svc.poll() is None, "service died: " + open(tmp_path / "pps_service.log").read()
        assert stop(svc) == 0
    finally:
        stop(sim)
        stop(svc)
        col.close()
    model, truth = pps_sim.load_truth(truth_path)
    pps = col.get("PPS")
    labelled, real, spurious = check_labels(pps, truth)
    sent = sum(e["sent"] for e in truth["edges"])
    assert real == sent, f"{real} of {sent} edges published"
    assert spurious > 0, "the test wants spurious edges"
    assert labelled >= real - 8, f"only {labelled} of {real} edges labelled"
    assert [m.header.seq for m in pps] == list(range(len(pps)))
    locked = [m for m in pps if m.state == LOCKED and m.gps_s >= 0]
    assert len(locked) >= duration - 14, f"LOCKED on {len(locked)} edges only"
    assert locked[-1].rate_error_ppm == pytest.approx(-45.0, abs=0.5)
    # the published GPS time of each LOCKED edge against the truth (1 us edge jitter)
    errs = [abs(m.header.t_ns - model.gps_of_host_ns(m.edge_host_ns)) / 1e3 for m in locked]
    med, p99, mx = quantiles(errs)
    print(f"PPS edge t_ns error: median {med:.2f} us, max {mx:.2f} us over {len(errs)} edges")
    assert mx < 5.0
    health = [h for h in col.get("HEALTH") if h.service == "rigsync-pps"]
    assert health and health[-1].checksum_errors > 0 and health[-1].sync in (1, 2)
    # chrony got one sample per LOCKED edge: true UTC minus system time, whole seconds included
    samples = []
    while True:
        try:
            samples.append(struct.unpack("qqdiiii", chrony.recv(64)))
        except BlockingIOError:
            break
    chrony.close()
    assert len(samples) >= len(locked) - 2 and all(x[6] == 0x534F434B for x in samples)
    offsets = [x[2] for x in samples]
    # the simulator labels its first edge with the coming real second: the system clock is 0..1 s ahead
    assert all(-1.01 < o < 0.01 for o in offsets), offsets
    assert max(offsets) - min(offsets) < 0.002


def test_imu_t_ns_on_gps_time_with_pps_and_dmu11(tmp_path):
    """The IMU's t_ns against the true GPS instant of every sample, split into the PPS mapping (this area: within
    2 us p99 this soon after the lock) and the device->host passive sync under it (rs_clock), which dominates."""
    from rigsync.sim.ptyprobe import hold_cpu_latency, pty_floor_ns
    # as on the appliance: the serial service holds CPU wake-ups at 0 us (PM QoS) and knows its transport's
    # fixed latency (here the pty's delivery floor, probed under the same request)
    qos = hold_cpu_latency(0)
    floor_us = pty_floor_ns() / 1e3
    col = Collector(URL, {"PPS": rigsync.pps_t, "IMU": rigsync.imu_t})
    duration = 40
    warmup_s = 15  # the PPS lock and the device->host envelope form first
    start_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC) + 1_500_000_000
    procs = []
    try:
        sim, svc, truth_path = start_pps(tmp_path, duration + 2, start_ns - 1_000_000_000,
                                         ("--rate-ppm", "35", "--missing-edges", "0.05", "--seed", "4"))
        procs += [sim, svc]
        link = str(tmp_path / "dmu11")
        imu_truth = str(tmp_path / "imu_truth.csv")
        dsim = start(python_module("rigsync.sim.dmu11", "--link", link, "--truth", imu_truth, "--duration",
                                   str(duration), "--start-ns", str(start_ns), "--drift-ppm", "20", "--delay", "usb"),
                     log=str(tmp_path / "dmu11_sim.log"))
        procs.append(dsim)
        assert wait_path(link), "DMU-11 simulator did not create its pty link"
        dsvc = start([paths.service("rigsync-dmu11"), "--port", link, "--lcm", URL, "--latency-us", f"{floor_us:.1f}"]
                     + (["--cpu-latency-us", "0"] if qos is not None else []),
                     log=str(tmp_path / "dmu11_service.log"), preload_shim=True)
        procs.append(dsvc)
        dsim.wait(timeout=duration + 30)
        time.sleep(0.3)
        assert dsvc.poll() is None, "rigsync-dmu11 died: " + open(tmp_path / "dmu11_service.log").read()
        assert svc.poll() is None, "rigsync-pps died: " + open(tmp_path / "pps_service.log").read()
    finally:
        for p in procs:
            stop(p, timeout=3)
        col.close()
        if qos is not None:
            os.close(qos)
    model, _ = pps_sim.load_truth(truth_path)
    truth = read_truth(imu_truth)
    imu = col.get("IMU")
    pps = col.get("PPS")
    assert len(imu) > 0.95 * len(truth)
    # pair messages with truth rows by the unwrapped counter (t_dev counts from the first sample)
    first = imu[0]
    k0 = next(int(r["k"]) for r in truth if int(r["counter"]) == first.counter)
    by_k = {int(r["k"]): r for r in truth}
    # the same PPS edges through the same fit (rigsync.timebase), causally, at the true sample instants
    tb = timebase.Timebase()
    next_edge = 0
    total, mapping, device, naive, states, ratio = [], [], [], [], {}, []
    for m in imu:
        states[m.header.sync] = states.get(m.header.sync, 0) + 1
        while next_edge < len(pps) and pps[next_edge].edge_host_ns + 1_000_000 < m.header.t_host_ns:
            tb.add_edge(pps[next_edge].edge_host_ns, pps[next_edge].gps_s)
            next_edge += 1
        r = by_k[m.header.t_dev - first.header.t_dev + k0]
        if m.header.sync != LOCKED or int(r["k"]) < warmup_s * 200:
            continue
        t_true_host = int(r["t_sample_ns"])
        true_gps = model.gps_of_host_ns(t_true_host)
        total.append(abs(m.header.t_ns - true_gps) / 1e3)
        ratio.append(abs(m.header.t_ns - true_gps) / m.header.t_sigma_ns)
        st, t_map, _ = tb.map(t_true_host)
        if st == LOCKED:
            mapping.append(abs(t_map - true_gps) / 1e3)
        device.append((model.host_of_gps_ns(m.header.t_ns) - t_true_host) / 1e3)
        naive.append(abs(m.header.t_host_ns - t_true_host + (t_true_host - model.host_of_gps_ns(true_gps))) / 1e3)
    assert states.get(LOCKED, 0) > 0.5 * len(imu), f"sync states {states}"
    assert len(mapping) > 0.9 * len(total) > 0
    med, p99, mx = quantiles(total)
    mmed, mp99, mmx = quantiles(mapping)
    dq = quantiles(device, (0.01, 0.5, 0.99))
    print(f"IMU t_ns vs true GPS instant, {len(total)} LOCKED samples: median {med:.1f} us, p99 {p99:.1f} us, "
          f"max {mx:.1f} us; naive (arrival) p99 {quantiles(naive)[1]:.0f} us")
    print(f"  PPS mapping part: median {mmed:.2f} us, p99 {mp99:.2f} us, max {mmx:.2f} us")
    print(f"  device->host part (signed): p1 {dq[0]:.1f} us, median {dq[1]:.1f} us, p99 {dq[2]:.1f} us")
    # the first tens of seconds after the lock fit few edges (1 us jitter each); the 1 us p99 over long runs is
    # pinned down by tests/unit/test_rs_timebase.c
    assert mp99 < 2.0, f"PPS mapping p99 {mp99:.2f} us"
    print(f"  pty floor probed {floor_us:.1f} us, PM QoS {'held' if qos is not None else 'not available'}")
    # end to end, a correctness bound: the 20 us target is a measurement on a quiet machine (`make bench` prints
    # it with the load); a loaded 2-core machine gives tens to hundreds of us. 1 ms still rules out what a wrong
    # program does: a second mislabelled, a FREE stamp, the arrival stamp (ms), a DMU-11 sample miscounted (5 ms),
    # the 1.5 ms of wire time not taken off
    assert p99 < 1000.0, f"p99 {p99:.1f} us"
    # and the stated t_sigma_ns covers it, the delivery floor's uncertainty in it (before: 180-238 ns LOCKED)
    sig = quantiles([m.header.t_sigma_ns / 1e3 for m in imu if m.header.sync == LOCKED])
    zq = quantiles(ratio, (0.5, 0.99))
    print(f"  stated t_sigma_ns LOCKED: median {sig[0]:.1f} us; |error| / sigma median {zq[0]:.2f}, p99 {zq[1]:.2f}")
    assert zq[1] <= 3.0, f"p99 of |t_ns error| / t_sigma_ns {zq[1]:.2f}"


def test_pps_service_picks_up_an_edge_source_that_appears_later(tmp_path):
    """The edge source is the driver's own device: the core retries its open with back-off until it works."""
    col = Collector(URL, {"PPS": rigsync.pps_t, "HEALTH": rigsync.health_t})
    fifo = str(tmp_path / "late" / "pps.fifo")   # the fifo source makes the fifo; its folder comes later
    log = str(tmp_path / "pps_service.log")
    svc = start([paths.service("rigsync-pps"), "--edge", "fifo:" + fifo, "--nmea", str(tmp_path / "no-gnss"),
                 "--lcm", URL], log=log)
    try:
        assert col.wait_for("HEALTH", lambda h: h.service == "rigsync-pps", timeout=10), open(log).read()
        h0 = [h for h in col.get("HEALTH") if h.service == "rigsync-pps"][-1]
        assert "edge source not open" in h0.status and not h0.connected
        os.mkdir(tmp_path / "late")
        # the core's back-off is at most 4 s
        assert wait_path(fifo, timeout=8), "the service did not retry its edge source: " + open(log).read()
        fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
        t0 = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        stamps = [t0 + k * 1_000_000_000 for k in range(3)]
        for s in stamps:
            os.write(fd, f"{s}\n".encode())
        assert col.wait_for("PPS", lambda m: m.edge_host_ns == stamps[-1], timeout=5), open(log).read()
        assert col.wait_for("HEALTH", lambda h: h.service == "rigsync-pps" and h.samples == 3, timeout=3)
        assert stop(svc) == 0
        os.close(fd)
    finally:
        stop(svc)
        col.close()
    assert [m.edge_host_ns for m in col.get("PPS")] == stamps
    text = open(log).read()
    assert "retrying with back-off" in text and "edges from fifo" in text
    last = [h for h in col.get("HEALTH") if h.service == "rigsync-pps"][-1]
    assert last.samples == 3 and "edge source not open" not in last.status and "NMEA port not open" in last.status


def test_pps_nmea_time_that_jumps_for_good_raises_a_loud_alarm_that_persists_and_is_never_followed(tmp_path):
    """NMEA time +1 h from second 8 on: the label jump is an alarm (log, HEALTH status, extras) that stays while
    the receiver disagrees, and the labels keep the PPS count: the time base never steps onto the jumped label."""
    col = Collector(URL, {"HEALTH": rigsync.health_t, "PPS": rigsync.pps_t})
    duration = 20
    start_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC) + 1_000_000_000
    sim, svc, truth_path = start_pps(tmp_path, duration, start_ns, ("--bad-checksum", "0", "--time-step", "8", "3600"))
    try:
        sim.wait(timeout=duration + 20)
        time.sleep(1.3)
        assert svc.poll() is None, "service died: " + open(tmp_path / "pps_service.log").read()
        assert stop(svc) == 0
    finally:
        stop(sim)
        stop(svc)
        col.close()
    log = open(tmp_path / "pps_service.log").read()
    health = [h for h in col.get("HEALTH") if h.service == "rigsync-pps"]
    extras = [dict(zip(h.extra_names, h.extra_values)) for h in health]
    before = [e for h, e in zip(health, extras) if h.header.t_host_ns < start_ns + 7_000_000_000]
    assert before and all(e["time_alarm"] == 0 for e in before), before
    assert "ALARM: the GPS time label jumped by +3600 s" in log, log
    assert extras[-1]["label_changes"] == 1 and extras[-1]["label_jump_s"] == 3600, extras[-1]
    assert extras[-1]["label_disagree_s"] == 3600 and extras[-1]["time_steps"] == 0, extras[-1]
    # it persists: every HEALTH from the jump's votes to the end says ALARM (before: 60 s, then silence)
    after = [(h, e) for h, e in zip(health, extras) if h.header.t_host_ns > start_ns + 12_000_000_000]
    assert after and all(e["time_alarm"] == 1 and h.status.startswith("ALARM: GPS time label jumped +3600 s")
                         for h, e in after), [h.status for h, _ in after]
    # the labels kept the PPS count: every labelled edge carries its true GPS second, LOCKED to the end (before:
    # 5 s HOLDOVER, then LOCKED at GPS time + 3600 s)
    with open(truth_path) as f:
        truth = json.load(f)
    pps = col.get("PPS")
    labelled, real, _ = check_labels(pps, truth)
    assert labelled >= duration - 6, (labelled, real)
    assert pps[-1].state == LOCKED and pps[-1].gps_s == truth["edges"][-1]["gps_s"]
    first = next(i for i, m in enumerate(pps) if m.state == LOCKED)
    assert all(m.state == LOCKED for m in pps[first:]), [(m.gps_s, m.state) for m in pps]


def run_pps_pair(tmp_path, duration, runs):
    """Several PPS simulators and services side by side, each on its own LCM port: {name: (pps msgs, health)}."""
    out, procs = {}, []
    start_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC) + 1_000_000_000
    cols = {}
    try:
        for name, (port, sim_args, svc_args) in runs.items():
            d = tmp_path / name
            d.mkdir()
            url = lcm_url(port)
            cols[name] = Collector(url, {"HEALTH": rigsync.health_t, "PPS": rigsync.pps_t})
            fifo, link, truth = str(d / "pps.fifo"), str(d / "gnss"), str(d / "pps_truth.json")
            sim = start(python_module("rigsync.sim.pps", "--fifo", fifo, "--link", link, "--truth", truth,
                                      "--duration", str(duration), "--start-ns", str(start_ns), *sim_args),
                        log=str(d / "pps_sim.log"))
            procs.append(sim)
            assert wait_path(link), open(d / "pps_sim.log").read()
            svc = start([paths.service("rigsync-pps"), "--edge", "fifo:" + fifo, "--nmea", link, "--lcm", url,
                         *svc_args], log=str(d / "pps_service.log"), preload_shim=True)
            procs.append(svc)
            out[name] = (sim, svc, truth, d)
        for name, (sim, svc, truth, d) in out.items():
            sim.wait(timeout=duration + 20)
        time.sleep(1.3)
        res = {}
        for name, (sim, svc, truth, d) in out.items():
            assert svc.poll() is None, open(d / "pps_service.log").read()
            assert stop(svc) == 0
            with open(truth) as f:
                t = json.load(f)
            res[name] = (cols[name].get("PPS"), [h for h in cols[name].get("HEALTH") if h.service == "rigsync-pps"],
                         t, open(d / "pps_service.log").read())
        return res
    finally:
        for p in procs:
            stop(p)
        for c in cols.values():
            c.close()


def test_pps_gps_minus_utc_comes_from_the_receiver_or_the_leap_second_file_not_only_a_flag(tmp_path):
    """A receiver whose GPS - UTC is 19 s (a leap second after the built-in 18): told by its PUBX,04, or by the
    leap-second file, every label is right (before: --leap-s 18 fixed, every label 1 s off)."""
    leap_list = tmp_path / "leap-seconds.list"
    # the real list's format; a leap second on 1 Jan 2025 (TAI - UTC 38: GPS - UTC 19) for the test
    leap_list.write_text("#\tleap seconds (test)\n#@\t4102444800\n2272060800\t10\t# 1 Jan 1972\n"
                         "3692217600\t37\t# 1 Jan 2017\n3944678400\t38\t# 1 Jan 2025 (not real)\n")
    duration = 10
    res = run_pps_pair(tmp_path, duration, {
        # the receiver says 19 (the file, were it read, 18: the receiver wins)
        "receiver": (7772, ("--leap-s", "19", "--pubx", "known", "--bad-checksum", "0"), ("--leap-file", "none")),
        "file": (7773, ("--leap-s", "19", "--bad-checksum", "0"), ("--leap-file", str(leap_list))),
        # a receiver that only has its firmware default (19D) is not believed: the flag's 18 then, 1 s off
        "default": (7774, ("--leap-s", "19", "--pubx", "default", "--bad-checksum", "0"), ("--leap-file", "none")),
    })
    for name, want_src in (("receiver", 3), ("file", 2)):
        pps, health, truth, log = res[name]
        labelled, real, _ = check_labels(pps, truth)
        assert labelled >= duration - 6, (name, labelled, real, log[-1500:])
        x = dict(zip(health[-1].extra_names, health[-1].extra_values))
        assert x["leap_s"] == 19 and x["leap_source"] == want_src, (name, x)
        assert pps[-1].leap_s == 19 and pps[-1].state == LOCKED
    pps, health, truth, log = res["default"]
    x = dict(zip(health[-1].extra_names, health[-1].extra_values))
    assert x["leap_s"] == 18 and x["leap_source"] == 0, x
    good = {e["stamp_ns"]: e["gps_s"] for e in truth["edges"]}
    assert all(m.gps_s == good[m.edge_host_ns] - 1 for m in pps if m.gps_s >= 0 and m.edge_host_ns in good)

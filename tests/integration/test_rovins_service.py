"""Integration: Rovins simulator (Std Bin / PHINS ASCII) -> pty, UDP or TCP -> rigsync-rovins -> LCM udpm loopback."""
import os
import signal
import socket
import statistics
import struct
import threading
import time

import lcm

import rigsync
from rigsync import paths
from rigtest import Collector, data_file, lcm_url, python_module, read_truth, start, stop, wait_path

PORT = 7710
URL = lcm_url(PORT)
ORIGIN = "45.0,5.0,200.0"


def free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def run(tmp_path, sim_args, svc_args, duration, serial=False, meanwhile=None):
    """Simulator + service for `duration` s; returns (ins msgs, rovins health msgs, truth rows, service log).
    meanwhile(svc), when given, runs once both are up (e.g. to stall the service)."""
    truth = str(tmp_path / "truth.csv")
    col = Collector(URL, {"INS": rigsync.ins_t, "HEALTH": rigsync.health_t})
    procs = []
    svc_log = str(tmp_path / "service.log")
    try:
        if serial:
            link = str(tmp_path / "rovins")
            sim = start(python_module("rigsync.sim.rovins", "--link", link, "--truth", truth, "--duration",
                                      str(duration), *sim_args), log=str(tmp_path / "sim.log"))
            procs.append(sim)
            assert wait_path(link), "simulator did not create its pty link"
            svc = start([paths.service("rigsync-rovins"), "--port", link, "--lcm", URL, *svc_args],
                        log=svc_log, preload_shim=True)
        else:
            port = free_udp_port()
            svc = start([paths.service("rigsync-rovins"), "--udp", f"127.0.0.1:{port}", "--lcm", URL, *svc_args],
                        log=svc_log)
            time.sleep(0.4)
            sim = start(python_module("rigsync.sim.rovins", "--udp", f"127.0.0.1:{port}", "--truth", truth,
                                      "--duration", str(duration), *sim_args), log=str(tmp_path / "sim.log"))
            procs.append(sim)
        procs.append(svc)
        if meanwhile:
            meanwhile(svc)
        sim.wait(timeout=duration + 30)
        time.sleep(1.3)   # one more HEALTH after the last output
        assert svc.poll() is None, "service died: " + open(svc_log).read()
        assert stop(svc) == 0, "service did not exit cleanly on SIGTERM"
    finally:
        for p in procs:
            stop(p, timeout=3)
        col.close()
    health = [h for h in col.get("HEALTH") if h.service == "rigsync-rovins"]
    return col.get("INS"), health, read_truth(truth), open(svc_log).read()


def check_against_truth(ins, truth, tol_local_m=1e-3):
    by_k = {int(r["k"]): r for r in truth}
    for m in ins:
        r = by_k[m.counter] if m.protocol == 0 else None
        if r is None:
            continue
        assert abs(m.heading_deg - float(r["heading_deg"])) < 1e-4
        assert abs(m.roll_deg - float(r["roll_deg"])) < 1e-4
        assert abs(m.lat_deg - float(r["lat_deg"])) < 1e-12
        assert abs((m.lon_deg - float(r["lon_deg"])) % 360.0) < 1e-12
        assert m.has_local
        assert abs(m.p_local_enu_m[0] - float(r["e_m"])) < tol_local_m
        assert abs(m.p_local_enu_m[1] - float(r["n_m"])) < tol_local_m
        assert m.header.t_dev == int(r["validity_100us"])


def test_rovins_stdbin_over_pty_end_to_end(tmp_path):
    ins, health, truth, log = run(tmp_path, ["--protocol", "stdbin", "--version", "3", "--rate", "10"],
                                  ["--protocol", "stdbin", "--origin", ORIGIN], duration=5.0, serial=True)
    assert len(truth) == 50
    assert len(ins) >= 48, log
    counters = [m.counter for m in ins]
    assert counters == list(range(counters[0], counters[0] + len(ins))), "telegrams lost or reordered"
    assert [m.header.seq for m in ins] == list(range(len(ins)))
    check_against_truth(ins, truth)
    m = ins[-1]
    assert m.protocol == 0 and m.protocol_version == 3 and m.complete
    assert m.navigation and m.internal_time and not m.ins_time and m.header.sync == 0
    assert list(m.blocks)[:2] == ["attitude_heading", "attitude_heading_sd"]
    # passive sync of the validity time: the stamp is the validity instant, not the end of the telegram
    by_k = {int(r["k"]): r for r in truth}
    errs_us = [(x.header.t_ns - int(by_k[x.counter]["t_sample_ns"])) / 1e3 for x in ins if x.counter >= 20]
    med = statistics.median(errs_us)
    p90 = sorted(abs(e) for e in errs_us)[int(0.9 * (len(errs_us) - 1))]
    worst = max(abs(e) for e in errs_us)
    print(f"rovins pty stamp error: median {med:.0f} us, p90 {p90:.0f} us, worst {worst:.0f} us "
          f"over {len(errs_us)} telegrams")
    # bounds loose enough for a loaded 2-core machine; typical: median ~0.1 ms, worst < 1 ms
    assert abs(med) < 2000, errs_us
    assert p90 < 5000, errs_us
    h = health[-1]
    assert h.samples == len(ins) and h.checksum_errors == 0
    assert any(x.connected for x in health)   # the simulator closes its pty at the end
    assert "stdbin V3" in h.status


def stall(svc, at_s, for_s):
    """Stops the service (SIGSTOP) at each of at_s seconds for for_s, as a loaded machine does to a reader: the
    telegrams sent meanwhile wait in the pty and arrive together, the one before them late."""
    t0 = time.monotonic()
    for at in at_s:
        time.sleep(max(0.0, t0 + at - time.monotonic()))
        os.kill(svc.pid, signal.SIGSTOP)
        time.sleep(for_s)
        os.kill(svc.pid, signal.SIGCONT)


def test_rovins_stdbin_counter_survives_reader_stalls(tmp_path):
    """A stalled reader gets two or more telegrams in one read, stamped with one arrival time: the validity
    counter runs 100 ms a telegram ahead of that host time. That is no device reset; t_dev stays the telegram's
    validity time and the stamps stay on the validity instants (under load a late telegram followed by an on-time
    one made the unwrapper 're-learn', and t_dev lost the late telegram's delay)."""
    stalls = (1.2, 2.0, 2.9, 3.6)
    ins, health, truth, log = run(tmp_path, ["--protocol", "stdbin", "--version", "3", "--rate", "10"],
                                  ["--protocol", "stdbin", "--origin", ORIGIN], duration=5.0, serial=True,
                                  meanwhile=lambda svc: stall(svc, stalls, 0.25))
    assert len(truth) == 50
    by_k = {int(r["k"]): r for r in truth}
    assert len(ins) >= 48, log
    counters = [m.counter for m in ins]
    assert counters == list(range(counters[0], counters[0] + len(ins))), "telegrams lost or reordered"
    wrong = [(m.counter, m.header.t_dev, int(by_k[m.counter]["validity_100us"])) for m in ins
             if m.header.t_dev != int(by_k[m.counter]["validity_100us"])]
    assert not wrong, f"(counter, t_dev, validity) mis-unwrapped: {wrong}"
    assert "device counter jumped" not in log, log
    # the stamps stay on the validity instants: a stall only delays arrivals, it never moves t_ns later
    errs_ms = [(x.header.t_ns - int(by_k[x.counter]["t_sample_ns"])) / 1e6 for x in ins if x.counter >= 10]
    assert max(abs(e) for e in errs_ms) < 20.0, errs_ms
    assert health[-1].checksum_errors == 0 and health[-1].dropped == 0


def test_rovins_ascii_bursts_survive_reader_stalls(tmp_path):
    """A reader stopped in the middle of a PHINS ASCII burst reads the rest of it later, in one go: still one burst,
    with its TIME__ (a gap between reads used to end the burst, and its first half went out without a time)."""
    stalls = [0.9 + 0.27 * i for i in range(10)]
    ins, health, truth, log = run(tmp_path, ["--protocol", "ascii", "--rate", "5"], ["--protocol", "ascii"],
                                  duration=4.0, serial=True, meanwhile=lambda svc: stall(svc, stalls, 0.12))
    by_v = {int(r["validity_100us"]): r for r in truth}
    assert len(ins) >= len(truth) - 2, log
    split = [(m.header.seq, m.validity_100us, list(m.blocks)) for m in ins[1:] if len(m.blocks) != 12]
    assert not split, f"bursts split by a reader stall: {split}"
    assert all(m.validity_100us in by_v for m in ins[1:])
    assert len({m.validity_100us for m in ins}) == len(ins), "a burst was published twice"


def test_rovins_ascii_over_udp_end_to_end(tmp_path):
    ins, health, truth, log = run(tmp_path, ["--protocol", "ascii", "--rate", "10"],
                                  ["--protocol", "ascii", "--origin", ORIGIN], duration=3.0)
    assert len(ins) == len(truth) == 30, log
    for m, r in zip(ins, truth):
        assert m.protocol == 1 and m.protocol_version == 0
        assert len(m.blocks) == 12 and m.blocks[0] == "HEHDT"
        assert abs(m.heading_deg - float(r["heading_deg"])) < 1e-3
        assert abs(m.lat_deg - float(r["lat_deg"])) < 1e-8
        assert abs(m.p_local_enu_m[1] - float(r["n_m"])) < 2e-3    # 8 decimals of a degree: ~1 mm
        assert m.header.t_dev == int(r["validity_100us"])
        assert m.navigation and m.internal_time
    assert health[-1].samples == 30 and health[-1].checksum_errors == 0
    assert "ascii" in health[-1].status


def test_rovins_corrupt_telegrams_counted_and_next_kept(tmp_path):
    ins, health, truth, log = run(tmp_path, ["--protocol", "stdbin", "--version", "4", "--rate", "20",
                                             "--corrupt-every", "5"], [], duration=2.0)
    bad = {int(r["k"]) for r in truth if r["status"] == "corrupted"}
    assert len(bad) == 8
    got = [m.counter for m in ins]
    assert set(got) == {int(r["k"]) for r in truth} - bad, log
    assert health[-1].checksum_errors == len(bad)
    assert health[-1].dropped == len([k for k in bad if k < max(got)])   # counter gaps a later telegram showed
    assert "checksum" in log


def test_rovins_uses_ins_time_when_pps_and_utc_detected(tmp_path):
    ins, health, truth, log = run(tmp_path, ["--protocol", "stdbin", "--version", "5", "--pps-utc"], [],
                                  duration=2.0)
    assert len(ins) == 20, log
    by_k = {int(r["k"]): r for r in truth}
    for m in ins:
        r = by_k[m.counter]
        assert m.ins_time and m.pps_detected and m.utc_detected
        assert m.header.sync == 1
        assert m.header.t_ns == int(r["gps_ns"])
        assert m.t_ins_minus_pps_ns == 0          # no PPS base on this bus: nothing to check against
        assert m.utc_date > 20200101
        assert abs(m.utc_time_of_day_s - int(r["validity_100us"]) * 1e-4) < 1e-9


def test_rovins_auto_detects_ascii_on_serial(tmp_path):
    ins, health, truth, log = run(tmp_path, ["--protocol", "ascii", "--rate", "5"], [], duration=3.0, serial=True)
    assert len(ins) >= 9 and all(m.protocol == 1 for m in ins), log
    assert "protocol: PHINS ASCII" in log
    # the burst is stamped from its first sentence's arrival and TIME__ (passive sync), not its last byte
    by_v = {int(r["validity_100us"]): r for r in truth}
    errs_us = sorted((m.header.t_ns - int(by_v[m.validity_100us]["t_sample_ns"])) / 1e3 for m in ins[4:])
    print(f"rovins ascii pty stamp error: median {statistics.median(errs_us):.0f} us, "
          f"worst {max(map(abs, errs_us)):.0f} us")
    assert abs(statistics.median(errs_us)) < 2000, errs_us


def frames_of(path):
    data = open(path, "rb").read()
    out, i = [], 0
    while i + 17 <= len(data):
        assert data[i:i + 2] == b"IX"
        v = data[i + 2]
        off = {2: 11, 3: 15, 4: 17, 5: 17}[v]
        size = struct.unpack(">H", data[i + off:i + off + 2])[0]
        out.append(data[i:i + size])
        i += size
    return out


def test_rovins_replays_real_v3_capture_through_the_service(tmp_path):
    """The real 17-frame V3 capture, one telegram a datagram, through the real service."""
    frames = frames_of(data_file("ixblue-stdbin/log_STDBIN_V3.log"))
    assert len(frames) == 17
    port = free_udp_port()
    col = Collector(URL, {"INS": rigsync.ins_t})
    svc = start([paths.service("rigsync-rovins"), "--udp", f"127.0.0.1:{port}", "--lcm", URL,
                 "--origin", "48.899099791755994,2.061999802664471,3004.5398"], log=str(tmp_path / "svc.log"))
    try:
        time.sleep(0.4)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for f in frames:
            s.sendto(f, ("127.0.0.1", port))
            time.sleep(0.02)
        s.close()
        assert col.wait_for("INS", lambda m: m.counter == 24, 5), open(tmp_path / "svc.log").read()
    finally:
        stop(svc)
        col.close()
    ins = col.get("INS")
    assert [m.counter for m in ins] == list(range(8, 25))
    m = ins[0]
    assert m.protocol_version == 3 and m.header.t_dev == 566983535
    assert abs(m.roll_deg - 0.809) < 1e-6 and abs(m.pitch_deg + 0.521) < 1e-6
    assert abs(m.q_nav_from_body[0] - 0.9999646544456482) < 1e-7
    assert m.ext_sensor_mask == 0x5ED7 and m.gnss_quality == 4 and len(m.blocks) == 42
    assert m.utc_date == 20190314 and m.pps_detected and m.utc_detected
    assert m.ins_time and m.header.sync == 1
    assert abs(m.p_local_enu_m[0]) < 1e-6 and abs(m.p_local_enu_m[1]) < 1e-6 and abs(m.p_local_enu_m[2]) < 1e-3
    assert ins[11].ext_sensor_mask == 0x5ED1 and ins[11].gnss_quality == -1


def test_rovins_reads_a_tcp_stream(tmp_path):
    frames = [open(data_file(f"ixblue-stdbin/{f}"), "rb").read()
              for f in ("log_STDBIN_V2.log", "log_STDBIN_V4.log", "log_STDBIN_V5.log")]
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]

    def serve():
        c, _ = srv.accept()
        blob = b"\x00junk" + b"".join(frames)
        for i in range(0, len(blob), 50):        # a stream cuts telegrams anywhere
            c.sendall(blob[i:i + 50])
            time.sleep(0.005)
        time.sleep(1.5)
        c.close()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    col = Collector(URL, {"INS": rigsync.ins_t})
    svc = start([paths.service("rigsync-rovins"), "--tcp", f"127.0.0.1:{port}", "--lcm", URL],
                log=str(tmp_path / "svc.log"))
    try:
        assert col.wait_for("INS", lambda m: m.counter == 22, 5), open(tmp_path / "svc.log").read()
    finally:
        stop(svc)
        col.close()
        srv.close()
    ins = col.get("INS")
    assert [(m.protocol_version, m.counter) for m in ins] == [(2, 2), (4, 23), (5, 22)]


def test_rovins_demo_summary_shows_ins_beside_the_dmu11_stream(tmp_path):
    """What `rigsync sim --sensors dmu11,rovins` prints: INS attitude next to the DMU-11 samples, from the log."""
    from rigsync.sim import rovins as rovins_sim
    duration = 3.0
    t_start = time.clock_gettime_ns(time.CLOCK_MONOTONIC) + 1_200_000_000
    log = str(tmp_path / "rig.lcm")
    procs = []
    try:
        procs.append(start([paths.lcm_logger(), "--quiet", f"--lcm-url={URL}", "--channel=INS|IMU", log],
                           log=str(tmp_path / "logger.log")))
        (sname, scmd, _), (vname, vcmd, shim), link, truth = rovins_sim.rig_commands(
            str(tmp_path), duration, t_start, paths.service("rigsync-rovins"), URL)
        sim = start(scmd, log=str(tmp_path / "sim-rovins.log"))
        procs.append(sim)
        dlink = str(tmp_path / "dmu11")
        dsim = start(python_module("rigsync.sim.dmu11", "--link", dlink, "--duration", str(duration),
                                   "--start-ns", str(t_start)), log=str(tmp_path / "sim-dmu11.log"))
        procs.append(dsim)
        assert wait_path(link) and wait_path(dlink)
        procs.append(start(vcmd, log=str(tmp_path / "rovins.log"), preload_shim=shim))
        procs.append(start([paths.service("rigsync-dmu11"), "--port", dlink, "--lcm", URL],
                           log=str(tmp_path / "dmu11.log"), preload_shim=True))
        sim.wait(timeout=duration + 30)
        dsim.wait(timeout=30)
        time.sleep(0.5)
    finally:
        for p in reversed(procs):
            stop(p, timeout=3)
    lines = rovins_sim.summary_lines(log, truth)
    text = "\n".join(lines)
    print(text)
    assert lines[0].startswith("INS: ") and "Std Bin V3" in lines[0]
    rows = [ln for ln in lines if "|" in ln][1:]
    assert len(rows) == 5 and all(" - " not in r.split("|")[1] for r in rows), text   # an IMU sample beside each
    assert "max error" in lines[-1] and float(lines[-1].split("max error ")[1].split()[0]) < 1e-3


def ins_minus_pps_base(tmp_path):
    """An INS on its own PPS-disciplined UTC time beside a PPS base on the bus, through the service over UDP for 3 s:
    returns (ins msgs, service log). (`make bench` prints the offsets too.)"""
    mono_minus_real = time.clock_gettime_ns(time.CLOCK_MONOTONIC) - time.time_ns()
    leap = 18
    stop_flag = threading.Event()
    pub = lcm.LCM(URL)

    def edge(unix_s):
        m = rigsync.pps_t()
        m.header = rigsync.header_t()
        m.edge_host_ns = unix_s * 1_000_000_000 + mono_minus_real
        m.gps_s = unix_s - 315964800 + leap
        m.leap_s = leap
        m.source = "test"
        m.header.t_host_ns = m.edge_host_ns
        m.header.t_dev = m.gps_s
        pub.publish("PPS", m.encode())

    def pps_loop():
        now_s = time.time_ns() // 1_000_000_000
        for s in range(now_s - 8, now_s + 1):     # a lock's worth of past edges at once
            edge(s)
        nxt = now_s + 1
        while not stop_flag.is_set():
            if time.time_ns() >= nxt * 1_000_000_000:
                edge(nxt)
                nxt += 1
            time.sleep(0.01)

    t = threading.Thread(target=pps_loop, daemon=True)
    port = free_udp_port()
    col = Collector(URL, {"INS": rigsync.ins_t})
    svc = start([paths.service("rigsync-rovins"), "--udp", f"127.0.0.1:{port}", "--lcm", URL],
                log=str(tmp_path / "svc.log"))
    try:
        time.sleep(0.4)
        t.start()
        time.sleep(0.5)
        sim = start(python_module("rigsync.sim.rovins", "--udp", f"127.0.0.1:{port}", "--duration", "3",
                                  "--pps-utc"), log=str(tmp_path / "sim.log"))
        sim.wait(timeout=30)
        time.sleep(0.5)
    finally:
        stop_flag.set()
        stop(svc)
        col.close()
    return col.get("INS"), open(tmp_path / "svc.log").read()


def test_rovins_checks_ins_time_against_a_locked_pps_base(tmp_path):
    """With a PPS base on the bus the service publishes INS time minus PPS-base stamp: it must be small."""
    ins, log = ins_minus_pps_base(tmp_path)
    assert len(ins) == 30, log
    offs_us = [m.t_ins_minus_pps_ns / 1e3 for m in ins[10:]]
    print(f"rovins INS time minus PPS base: median {statistics.median(offs_us):.0f} us, "
          f"max |.| {max(abs(x) for x in offs_us):.0f} us")
    assert all(m.ins_time and m.header.sync == 1 for m in ins)
    assert all(m.t_ins_minus_pps_ns != 0 for m in ins[5:])      # the check is live, not the n/a value
    p90 = sorted(abs(x) for x in offs_us)[int(0.9 * (len(offs_us) - 1))]
    # within a couple of ms quiet (`make bench` prints it): the passive sync of 3 s of telegrams sent by a Python
    # process; on a loaded machine some ms. 10 ms still rules out a mislabelled second or a telegram period
    assert abs(statistics.median(offs_us)) < 10000 and p90 < 20000, offs_us


def test_rovins_tcp_server_that_stops_accepting_does_not_block_the_service(tmp_path):
    """A TCP server whose accept queue is full drops the SYN: connect() must time out, not hang the loop."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(0)                         # never accepts: the queue holds one connection
    port = srv.getsockname()[1]
    fillers = []
    try:
        for _ in range(4):                # fill the accept queue
            c = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            c.setblocking(False)
            c.connect_ex(("127.0.0.1", port))
            fillers.append(c)
        time.sleep(0.2)
        probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        probe.settimeout(0.5)
        try:
            probe.connect(("127.0.0.1", port))
            hangs = False
        except (socket.timeout, TimeoutError):
            hangs = True
        finally:
            probe.close()
        assert hangs, "precondition: a connect to the full server should hang"
        col = Collector(URL, {"HEALTH": rigsync.health_t})
        log = str(tmp_path / "svc.log")
        svc = start([paths.service("rigsync-rovins"), "--tcp", f"127.0.0.1:{port}", "--lcm", URL], log=log)
        try:
            time.sleep(5.0)
            assert svc.poll() is None, open(log).read()
            health = [h for h in col.get("HEALTH") if h.service == "rigsync-rovins"]
            # HEALTH at 1 Hz goes on while the server does not answer (blocked in connect(): none for 20 s)
            assert len(health) >= 3, f"{len(health)} HEALTH in 5 s: " + open(log).read()
            assert stop(svc) == 0, "service did not exit cleanly on SIGTERM while connecting"
        finally:
            stop(svc, timeout=3)
            col.close()
        text = open(log).read()
        assert "cannot connect to TCP" in text and f"127.0.0.1:{port}" in text, text
    finally:
        for c in fillers:
            c.close()
        srv.close()


def test_rovins_ascii_burst_without_its_positi_has_no_position_not_zeros(tmp_path):
    """A burst whose POSITI was rejected (bad checksum): its position is missing (valid bit clear, NaN), not 0/0/0."""
    import math

    from rigsync.sim import rovins as rovins_sim
    s = {"heading": 10.0, "roll": 1.0, "pitch": -2.0, "lat": 45.1, "lon": 5.2, "alt": 210.0,
         "v_e": 1.0, "v_n": 2.0, "v_u": 0.0}
    good = rovins_sim.encode_ascii(s)
    i = good.index(b"$PIXSE,POSITI")
    j = good.index(b"\r\n", i)
    bad = good[:j - 2] + (b"00" if good[j - 2:j] != b"00" else b"11") + good[j:]   # POSITI's checksum broken
    port = free_udp_port()
    col = Collector(URL, {"INS": rigsync.ins_t})
    svc = start([paths.service("rigsync-rovins"), "--udp", f"127.0.0.1:{port}", "--lcm", URL, "--protocol", "ascii"],
                log=str(tmp_path / "svc.log"))
    try:
        time.sleep(0.4)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for d in (good, bad, good):
            tx.sendto(d, ("127.0.0.1", port))
            time.sleep(0.1)
        tx.close()
        assert col.wait_for("INS", lambda m: len(col.get("INS")) >= 3, 5), open(tmp_path / "svc.log").read()
    finally:
        stop(svc)
        col.close()
    ins = col.get("INS")
    P = rigsync.ins_t.VALID_POSITION
    assert [bool(m.valid & P) for m in ins] == [True, False, True]
    assert abs(ins[0].lat_deg - 45.1) < 1e-8 and abs(ins[2].alt_m - 210.0) < 1e-3
    # before: lat 0 / lon 0 / alt 0 with a 2 cm sigma, published as a complete output
    m = ins[1]
    assert math.isnan(m.lat_deg) and math.isnan(m.lon_deg) and math.isnan(m.alt_m), (m.lat_deg, m.lon_deg, m.alt_m)
    assert not m.has_local and "POSITI" not in m.blocks
    # what it did send is there
    assert m.valid & rigsync.ins_t.VALID_ATTITUDE and abs(m.heading_deg - 10.0) < 1e-3

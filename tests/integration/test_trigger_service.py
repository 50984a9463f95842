"""Integration: the sync board's core behind a pty (build/bin/sb_sim_pty: simulated crystal and PPS, real time)
-> rigsync-trigger -> TRIGGER on LCM udpm, with PPS edges on LCM for the host time base: trigger times against
the simulator's truth, sequence, the host side of the command set."""
import os
import subprocess
import threading
import time

import pytest

import rigsync
from rigsync import paths
from rigtest import Collector, lcm_url, start, stop, wait_path

URL = lcm_url(7741)


def _built():
    try:
        paths.service("rigsync-trigger")
    except FileNotFoundError:
        return False
    return os.path.exists(os.path.join(paths.BUILD, "bin", "sb_sim_pty"))


pytestmark = pytest.mark.skipif(not _built(), reason="rigsync-trigger or sb_sim_pty not built")


def _pps_publisher(url, gps_minus_mono_ns, stop_ev):
    """rigsync-pps' part: a PPS edge at every whole GPS second (host CLOCK_MONOTONIC), labelled."""
    import lcm
    lc = lcm.LCM(url)
    while not stop_ev.is_set():
        now = time.monotonic_ns()
        g = now + gps_minus_mono_ns
        s = g // 1_000_000_000
        edge = s * 1_000_000_000 - gps_minus_mono_ns
        m = rigsync.pps_t()
        m.header = rigsync.header_t()
        m.header.t_ns = s * 1_000_000_000
        m.header.t_host_ns = edge
        m.header.t_dev = s
        m.header.sync = 1
        m.edge_host_ns = edge
        m.gps_s = s
        m.leap_s = 18
        m.state = 1
        m.source = "test"
        lc.publish("PPS", m.encode())
        time.sleep((edge + 1_000_000_000 + 20_000_000 - time.monotonic_ns()) / 1e9)


def run_board(tmp_path, service_args, seconds, sim_args=()):
    link = str(tmp_path / "board")
    truth = str(tmp_path / "truth.txt")
    gps_minus_mono = (int(time.time() * 1e9) - 315964800 * 10**9 + 18 * 10**9) - time.monotonic_ns()
    sim = start([os.path.join(paths.BUILD, "bin", "sb_sim_pty"), "--link", link, "--truth", truth,
                 "--gps-minus-mono-ns", str(gps_minus_mono), *sim_args], log=str(tmp_path / "sim.log"))
    stop_ev = threading.Event()
    pps = threading.Thread(target=_pps_publisher, args=(URL, gps_minus_mono, stop_ev), daemon=True)
    col = Collector(URL, {"TRIGGER": rigsync.trigger_t, "HEALTH": rigsync.health_t})
    svc = None
    try:
        assert wait_path(link, 10), "the board simulator made no pty"
        pps.start()
        time.sleep(1.2)  # the host time base locks on two edges
        log = str(tmp_path / "service.log")
        svc = start([paths.service("rigsync-trigger"), "--port", link, "--lcm", URL, *service_args], log=log,
                    preload_shim=True)
        time.sleep(seconds)
        rc = stop(svc)
    finally:
        if svc and svc.poll() is None:
            svc.kill()
        stop_ev.set()
        stop(sim)
        col.close()
    with open(str(tmp_path / "service.log")) as f:
        slog = f.read()
    with open(truth) as f:
        t = {int(w[0]): int(w[1]) for w in (line.split() for line in f) if len(w) >= 2}
    health = [h for h in col.get("HEALTH") if h.service == "rigsync-trigger"]
    return dict(triggers=col.get("TRIGGER"), truth=t, health=health, log=slog, rc=rc)


def test_trigger_service_reports_every_trigger_on_gps_time_within_a_microsecond(tmp_path):
    r = run_board(tmp_path, ["--rate", "20", "--exposure-us", "2000", "--mid-exposure"], 10)
    assert r["rc"] == 0, r["log"]
    trig = r["triggers"]
    assert len(trig) > 100, f"{len(trig)} triggers in 10 s\n{r['log']}"
    seqs = [m.trigger_seq for m in trig]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "trigger_seq not +1 per message"
    hseq = [m.header.seq for m in trig]
    assert hseq == list(range(hseq[0], hseq[0] + len(hseq)))
    locked = [m for m in trig if m.header.sync == 1]
    # the board locks on its third PPS edge, about 3 s after the simulator starts
    assert len(locked) > 50, f"only {len(locked)} LOCKED triggers\n{r['log']}"
    errs = []
    for m in locked:
        # the board's seq is trigger_seq (the service's unwrap starts at the board's first)
        true_ns = r["truth"][m.trigger_seq]
        errs.append(m.header.t_ns - true_ns)
        # 20 Hz, mid-exposure: the trigger fires 1 ms before each 50 ms grid point of GPS time
        assert (m.header.t_ns + 1_000_000) % 50_000_000 == 0, f"t_ns {m.header.t_ns} off the shifted grid"
        assert m.rate_hz == 20
    errs.sort(key=abs)
    p99 = abs(errs[int(0.99 * (len(errs) - 1))])
    print(f"rigsync-trigger t_ns - true trigger edge: p99 {p99} ns, max {abs(errs[-1])} ns over {len(errs)}")
    assert abs(errs[-1]) < 1000, f"a LOCKED trigger's t_ns is {errs[-1]} ns off the truth"
    h = r["health"][-1]
    x = dict(zip(h.extra_names, h.extra_values))
    assert x["gps_seconds"] == 1 and x["board_state"] == 1 and x["refused_commands"] == 0, x
    assert h.samples == len(trig) and h.checksum_errors == 0 and h.dropped == 0
    assert "second offset" in r["log"]


def test_trigger_service_reports_a_refused_command_and_rejects_a_bad_rate(tmp_path):
    r = run_board(tmp_path, ["--rate", "20", "--width-us", "60000"], 3)
    assert "refused WIDTH_US: bad value" in r["log"], r["log"]
    x = dict(zip(r["health"][-1].extra_names, r["health"][-1].extra_values))
    assert x["refused_commands"] >= 1
    bad = subprocess.run([paths.service("rigsync-trigger"), "--port", "/nonexistent", "--rate", "7"],
                         capture_output=True, text=True, timeout=10)
    assert bad.returncode == 2 and "does not divide the second" in bad.stderr
    nop = subprocess.run([paths.service("rigsync-trigger")], capture_output=True, text=True, timeout=10)
    assert nop.returncode == 2 and "--port PATH is required" in nop.stderr

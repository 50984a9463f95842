"""Integration: what a C service receives over LCM is never lost silently (issue 14, "Silent loss").

A service stalled while a burst arrives (SIGSTOP: the host did not schedule it) must get the whole burst once it
runs again (LCM's default queue of 30 messages a subscription dropped the rest without a word), and what is lost
before it (the sender's own gaps, the kernel's socket buffer) is counted on HEALTH from the senders' header.seq.
"""
import os
import signal
import time

import lcm

import rigsync
from rigsync import paths
from rigtest import Collector, start, stop

PORT = 7771
# a socket buffer that holds the whole stalled burst: the loss under test is the service's own queue
URL = f"udpm://239.255.76.67:{PORT}?ttl=0&recv_buf_size=4000000"


def pps_msg(seq):
    m = rigsync.pps_t()
    m.header = rigsync.header_t()
    m.header.seq = seq
    m.edge_host_ns = 1_000_000_000 + seq
    m.gps_s = -1
    m.source = "test"
    return m


def extras(h):
    return dict(zip(h.extra_names, h.extra_values))


def test_a_stalled_service_gets_the_whole_burst_and_counts_what_the_senders_lost(tmp_path):
    col = Collector(URL, {"HEALTH": rigsync.health_t})
    # no device: the service runs its loop (LCM, HEALTH) and retries the port
    svc = start([paths.service("rigsync-dmu11"), "--port", str(tmp_path / "none"), "--lcm", URL],
                log=str(tmp_path / "service.log"))
    lc = lcm.LCM(URL)
    try:
        assert col.wait_for("HEALTH", lambda h: h.service == "rigsync-dmu11", 10), "no HEALTH from the service"
        gaps = {100, 101, 500, 900, 1203}        # seqs the sender never sent
        sent = 0
        os.kill(svc.pid, signal.SIGSTOP)          # the stall: the burst piles up while the service does not run
        try:
            for seq in range(1205):
                if seq in gaps:
                    continue
                lc.publish("PPS", pps_msg(seq).encode())
                sent += 1
                if seq % 100 == 0:
                    time.sleep(0.002)
        finally:
            os.kill(svc.pid, signal.SIGCONT)

        def counted(h):
            x = extras(h)
            return h.service == "rigsync-dmu11" and x.get("rx_PPS", 0) + x.get("rx_dropped_PPS", 0) >= 1205
        assert col.wait_for("HEALTH", counted, 10), (
            "HEALTH never accounted for the burst: " + str([extras(h) for h in col.get("HEALTH")][-1:]))
        time.sleep(1.2)
        x = extras([h for h in col.get("HEALTH") if h.service == "rigsync-dmu11"][-1])
        assert x["rx_PPS"] == sent, f"the stalled service lost {sent - x['rx_PPS']} of {sent} PPS messages"
        assert x["rx_dropped_PPS"] == len(gaps)
        assert x["rx_dropped"] == len(gaps)
        assert svc.poll() is None
        assert stop(svc) == 0
        log = open(tmp_path / "service.log").read()
        assert "PPS messages lost" in log, log[-2000:]
    finally:
        stop(svc)
        col.close()

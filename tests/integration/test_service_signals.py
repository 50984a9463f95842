"""Integration: every C service built on the core stops cleanly on SIGHUP, SIGTERM and SIGINT: a final HEALTH on
udpm loopback after the signal, then exit 0 (on SIGHUP the services used to die without either)."""
import signal
import time

import pytest
import rigsync
from rigsync import paths
from rigtest import Collector, lcm_url, start, stop

PORT = 7760
URL = lcm_url(PORT)

# each service with a device that is not there: the core keeps retrying it and publishes HEALTH meanwhile
SERVICES = {
    "rigsync-dmu11": ["--port", "/nonexistent/rigsync-dmu11"],
    "rigsync-rovins": ["--port", "/nonexistent/rigsync-rovins"],
    "rigsync-pps": ["--edge", "fifo:/nonexistent/pps.fifo", "--nmea", "/nonexistent/rigsync-gnss"],
}


def read(path):
    with open(path) as f:
        return f.read()


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
@pytest.mark.parametrize("service", sorted(SERVICES))
def test_stop_signal_publishes_a_final_health_and_exits_0(tmp_path, service, sig):
    col = Collector(URL, {"HEALTH": rigsync.health_t})
    log = str(tmp_path / "service.log")
    svc = start([paths.service(service), *SERVICES[service], "--lcm", URL], log=log)
    try:
        assert col.wait_for("HEALTH", lambda h: h.service == service, timeout=10), \
            "no periodic HEALTH: " + read(log)
        # signal just after a periodic HEALTH: the next periodic one is a second away
        n_before = len([h for h in col.get("HEALTH") if h.service == service])
        t_signal = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        rc = stop(svc, sig=sig, timeout=5)
        t_exit = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        time.sleep(0.2)
    finally:
        stop(svc)
        col.close()
    assert rc == 0, f"{service} exit code {rc} on {sig.name}: " + read(log)
    assert (t_exit - t_signal) < 900_000_000, f"{service} took {(t_exit - t_signal) / 1e6:.0f} ms to stop"
    with col.lock:
        after = [m for t, m in col.msgs["HEALTH"] if m.service == service and t >= t_signal]
    assert after, f"{service}: no final HEALTH after {sig.name}"
    final = after[-1]
    assert final.header.seq >= n_before and not final.connected
    assert "stopping" in read(log)

"""Test helpers: start real processes, collect LCM messages on udpm loopback, read truth files."""
import csv
import os
import select
import signal
import subprocess
import sys
import threading
import time

import lcm
import pytest

from rigsync import paths
from rigsync.procs import stop_process, wait_path  # noqa: F401 (tests import wait_path from here)

REPO = paths.REPO
TEST_DATA = os.path.join(REPO, "tests", "data")


def data_file(rel):
    """The path of reference file REL in tests/data (tests/data/README.md says where each came from); a missing
    one fails the test, naming it, instead of an error deep inside the test."""
    path = os.path.join(TEST_DATA, rel)
    if not os.path.isfile(path):
        pytest.fail(f"reference data file {path} is missing (tests/data/README.md lists the files and their sources)",
                    pytrace=False)
    return path


def make_install(dest, prefix="/usr"):
    """Runs the project's `make install` into the folder dest with PREFIX=prefix; fails the test with make's output."""
    r = subprocess.run(["make", "-C", paths.REPO, "--no-print-directory", "install", f"DESTDIR={dest}",
                        f"PREFIX={prefix}"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return dest


def lcm_url(port):
    return f"udpm://239.255.76.67:{port}?ttl=0"


class Collector:
    """Subscribes to channels on an LCM URL in a background thread and keeps (recv_ns, channel, msg)."""

    def __init__(self, url, channels):
        self.lc = lcm.LCM(url)
        self.msgs = {}
        self.lock = threading.Lock()
        self._stop = False
        for ch, typ in channels.items():
            self.msgs[ch] = []
            # LCM's default queue of 30 a subscription drops a burst (a stalled service's) before the test sees it
            self.lc.subscribe(ch, self._handler(ch, typ)).set_queue_capacity(10000)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _handler(self, ch, typ):
        def h(channel, data):
            m = typ.decode(data)
            with self.lock:
                self.msgs[ch].append((time.clock_gettime_ns(time.CLOCK_MONOTONIC), m))
        return h

    def _run(self):
        fd = self.lc.fileno()
        while not self._stop:
            r, _, _ = select.select([fd], [], [], 0.05)
            if r:
                self.lc.handle()

    def get(self, ch):
        with self.lock:
            return [m for _, m in self.msgs[ch]]

    def wait_for(self, ch, pred, timeout):
        end = time.time() + timeout
        while time.time() < end:
            if any(pred(m) for m in self.get(ch)):
                return True
            time.sleep(0.05)
        return False

    def close(self):
        self._stop = True
        self.thread.join(timeout=2)


def start(cmd, env=None, log=None, preload_shim=False):
    """Starts a real process; its output goes to the file `log` (kept for failure messages)."""
    e = dict(os.environ)
    if env:
        e.update(env)
    if preload_shim:
        e["LD_PRELOAD"] = paths.pty_shim()
    out = open(log, "w") if log else subprocess.DEVNULL
    return subprocess.Popen(cmd, env=e, stdout=out, stderr=subprocess.STDOUT)


def stop(proc, sig=signal.SIGTERM, timeout=5):
    """Stops a process with a signal; returns its exit code (kills it after timeout)."""
    return stop_process(proc, sig, timeout)


def read_truth(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def python_module(mod, *args):
    return [sys.executable, "-m", mod, *args]


def quantiles(values, qs=(0.5, 0.99, 1.0)):
    v = sorted(values)
    if not v:
        return [float("nan")] * len(qs)
    return [v[min(len(v) - 1, int(q * (len(v) - 1) + 0.5))] for q in qs]


def replayed_poses(estimator, rig, log, out_dir, channels=("IMU", "FIX")):
    """The POSE messages (bytes, in order) that `estimator --replay` makes of the log's messages on `channels` (what
    a live test published): a live service on the same messages must give these, byte for byte."""
    from rigsync import logwrite
    name = os.path.splitext(os.path.basename(log))[0]
    published, replayed = os.path.join(out_dir, name + ".published.lcm"), os.path.join(out_dir, name + ".replayed.lcm")
    logwrite.write_events(published, [(e.timestamp * 1000, e.channel, e.data) for e in lcm.EventLog(log, "r")
                                      if e.channel in channels], epoch_us=0, sort=False)
    r = subprocess.run([estimator, "--rig", rig, "--replay", published, "--out", replayed, "--quiet"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return [e.data for e in lcm.EventLog(replayed, "r") if e.channel == "POSE"]

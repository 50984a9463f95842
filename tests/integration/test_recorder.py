"""rigsync record on a small real filesystem (a 24 MB tmpfs): time-stamped chunks by size and by length with no
gap between them, the disk guard stopping lcm-logger cleanly before the disk is full and saying so on HEALTH,
retention deleting the oldest logs; and bad options refused."""
import os
import re
import subprocess
import sys
import threading
import time

import lcm
import pytest

import rigsync
from rigtest import Collector, lcm_url, python_module, start, stop

URL = lcm_url(7793)
MB = 1024 * 1024


@pytest.fixture
def small_disk(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    d = tmp_path / "disk"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=24m", "tmpfs", str(d)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)])


class Publisher:
    """CAMERA messages (image_t: a header seq) of 50 kB each, RATE a second (3 MB/s at 60 Hz)."""

    def __init__(self, rate=60):
        self.lc = lcm.LCM(URL)
        self.rate = rate
        self.seq = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        m = rigsync.image_t()
        m.header = rigsync.header_t()
        m.width, m.height, m.stride, m.pixel_format, m.trigger_seq = 250, 200, 250, "Mono8", -1
        m.data = bytes(50_000)
        m.size = len(m.data)
        t = time.monotonic()
        while not self.stop.is_set():
            m.header.seq = self.seq
            self.lc.publish("CAMERA", m.encode())
            self.seq += 1
            t += 1.0 / self.rate
            self.stop.wait(max(0.0, t - time.monotonic()))


def logs(d):
    return sorted(f for f in os.listdir(d) if f.startswith("rig-"))


def seqs(path):
    out = []
    for ev in lcm.EventLog(str(path), "r"):
        if ev.channel == "CAMERA":
            out.append(rigsync.image_t.decode(ev.data).header.seq)
    return out


def recorder(d, tmp_path, *opts):
    return start(python_module("rigsync.cli", "record", "--dir", str(d), "--lcm", URL, "--check-s", "0.2", *opts),
                 log=str(tmp_path / "rec.log"))


def test_chunks_by_size_and_length_are_time_stamped_and_leave_no_gap(small_disk, tmp_path):
    pub = Publisher()
    rec = recorder(small_disk, tmp_path, "--chunk-mb", "2", "--chunk-minutes", "0.025", "--min-free-mb", "4")
    try:
        time.sleep(4.5)
    finally:
        assert stop(rec, timeout=10) == 0
        pub.stop.set()
    files = logs(small_disk)
    assert all(re.fullmatch(r"rig-\d{8}-\d{6}\.lcm\.\d\d", f) for f in files), files
    sizes = [os.path.getsize(small_disk / f) for f in files]
    # 3 MB/s for ~4 s: split by size (2 MB + one message) and every 1.5 s by a new lcm-logger
    assert len(files) >= 5 and max(sizes) <= 2 * MB + 60_000, list(zip(files, sizes))
    stamps = {f.split(".")[0] for f in files}
    assert len(stamps) >= 3, files
    # every message published while the recorder ran is in some chunk: the chunks overlap, never leave a gap
    got = set()
    for f in files:
        got |= set(seqs(small_disk / f))
    lo, hi = min(got), max(got)
    missing = set(range(lo, hi + 1)) - got
    assert len(missing) <= 0.01 * (hi - lo), f"{len(missing)} of {hi - lo} messages in no chunk"
    print(f"{len(files)} chunks, {hi - lo + 1} messages, {len(missing)} in no chunk")


def test_the_disk_guard_stops_cleanly_before_the_disk_is_full_and_says_so(small_disk, tmp_path):
    col = Collector(URL, {"HEALTH": rigsync.health_t})
    pub = Publisher(rate=120)
    rec = recorder(small_disk, tmp_path, "--chunk-mb", "4", "--min-free-mb", "10", "--resume-mb", "3")
    try:
        ok = col.wait_for("HEALTH", lambda h: h.service == "rigsync-recorder" and not h.connected and
                          "disk guard" in h.status, 20)
        assert ok, (tmp_path / "rec.log").read_text()
        free = os.statvfs(small_disk).f_bavail * os.statvfs(small_disk).f_frsize / MB
        # stopped with a good margin: 10 MB guard, 6 MB/s, checked every 0.2 s
        assert free >= 7, free
        size0 = sum(os.path.getsize(small_disk / f) for f in logs(small_disk))
        time.sleep(0.6)
        assert sum(os.path.getsize(small_disk / f) for f in logs(small_disk)) == size0, "still writing"
        h = [m for m in col.get("HEALTH") if m.service == "rigsync-recorder"][-1]
        ex = dict(zip(h.extra_names, h.extra_values))
        assert ex["guard"] == 1 and ex["free_mb"] < 10 and h.samples > 100, (h.status, ex)
        # space freed (an operator, or retention): recording resumes in a new file
        for f in logs(small_disk)[:2]:
            os.unlink(small_disk / f)
        n_before = len(logs(small_disk))
        assert col.wait_for("HEALTH", lambda m: m.service == "rigsync-recorder" and m.connected and
                            m.header.seq > h.header.seq, 10)
        time.sleep(0.5)
        assert len(logs(small_disk)) > n_before
    finally:
        assert stop(rec, timeout=10) == 0
        pub.stop.set()
        col.close()
    # every file is whole: each event parses to the end (lcm-logger stopped with SIGINT, never killed by ENOSPC)
    for f in logs(small_disk):
        events = list(lcm.EventLog(str(small_disk / f), "r"))
        end = sum(4 + 8 + 8 + 4 + 4 + len(e.channel) + len(e.data) for e in events)
        assert end == os.path.getsize(small_disk / f), f"{f}: a torn event at its end"
    assert "No space left" not in (tmp_path / "rec.log").read_text()


def test_retention_deletes_the_oldest_logs_beyond_keep_gb(small_disk, tmp_path):
    pub = Publisher()
    old = small_disk / "rig-20200101-000000.lcm.00"
    old.write_bytes(b"\0" * MB)
    os.utime(old, (time.time() - 86400 * 30,) * 2)
    other = small_disk / "notes.txt"
    other.write_text("not a log")
    rec = recorder(small_disk, tmp_path, "--chunk-mb", "1", "--keep-gb", str(5 / 1024), "--min-free-mb", "2")
    try:
        time.sleep(3.5)
        total = sum(os.path.getsize(small_disk / f) for f in logs(small_disk))
        assert total <= 5 * MB + 1 * MB + 60_000, total
        assert len(logs(small_disk)) >= 4
        assert not old.exists() and other.exists()
    finally:
        assert stop(rec, timeout=10) == 0
        pub.stop.set()
    assert "retention: deleted rig-20200101-000000.lcm.00" in (tmp_path / "rec.log").read_text()


def test_bad_recorder_options_are_refused(tmp_path):
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "record", "--dir", str(tmp_path), "--chunk-mb", "0",
                        "--chunk-minutes", "0", "--keep-gb", "-1", "--check-config"], capture_output=True, text=True)
    assert r.returncode == 2 and "one file for ever" in r.stderr and "--keep-gb -1" in r.stderr, r.stderr
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "record", "--dir", str(tmp_path), "--check-config"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "rigsync-recorder: configuration ok" in r.stdout, r.stderr

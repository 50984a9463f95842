"""The DMU-11 simulator started late (its start instant already past, as on a busy box where its imports and the
motion took longer than the rig's lead) must not write the past in one burst: a device never does, and the burst
used to overflow the recorder's queue and put seconds of error on the rig summary."""
import csv
import os
import select
import time
import tty

from rigsync.procs import wait_path
from rigtest import python_module, start, stop

FRAME = 68


def test_dmu11_sim_started_late_sends_no_backlog_and_marks_the_samples_it_never_sent(tmp_path):
    link, truth = str(tmp_path / "dmu11"), str(tmp_path / "truth.csv")
    late_start = time.clock_gettime_ns(time.CLOCK_MONOTONIC) - 2_000_000_000   # 2 s in the past: 400 samples
    sim = start(python_module("rigsync.sim.dmu11", "--link", link, "--truth", truth, "--duration", "3",
                              "--start-ns", str(late_start)))
    try:
        assert wait_path(link, 30), "the simulator made no pty link"
        fd = os.open(link, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        got, first = b"", None
        end = time.monotonic() + 20
        while time.monotonic() < end:
            r, _, _ = select.select([fd], [], [], 0.5)
            if r:
                try:
                    chunk = os.read(fd, 65536)
                except BlockingIOError:
                    continue
                if chunk and first is None:
                    first = time.monotonic()
                got += chunk
            if first is not None and time.monotonic() - first > 0.3:
                break
        os.close(fd)
    finally:
        stop(sim)
    assert first is not None, "no frame arrived"
    # 0.3 s of a 200 Hz device is ~60 frames (plus the USB-like delivery bursts); the backlog was 400 at once
    assert len(got) // FRAME < 150, f"{len(got) // FRAME} frames in the first 0.3 s: the simulator wrote its past"
    rows = list(csv.DictReader(open(truth)))
    skipped = [r for r in rows if r["status"] == "not_started"]
    assert len(skipped) >= 350, f"{len(skipped)} samples marked not_started"
    assert all(int(r["k"]) < int(rows[len(skipped)]["k"]) for r in skipped), "not_started samples are the first ones"

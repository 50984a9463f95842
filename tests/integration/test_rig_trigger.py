"""The simulated rig with the sync board (`rigsync sim --sensors pps,trigger`): the board's firmware core behind a
pty on the rig's GPS time, rigsync-trigger, lcm-logger; every recorded trigger against the board's truth."""
import re
import subprocess
import sys

import lcm
import pytest

import rigsync


def test_rig_sim_with_the_sync_board_records_every_trigger_on_gps_time(tmp_path):
    out = tmp_path / "rig"
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "sim", "--duration", "10", "--out", str(out),
                        "--sensors", "pps,trigger", "--lcm", "udpm://239.255.76.67:7743?ttl=0"],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    m = re.search(r"TRIGGER: (\d+) reports, (\d+) LOCKED on GPS seconds, (\d+) sequence steps other than \+1", r.stdout)
    assert m, r.stdout
    reports, locked, steps = map(int, m.groups())
    assert reports >= 150 and locked >= 80 and steps == 0, r.stdout
    mx = float(re.search(r"trigger edge t_ns - true GPS time: median [\d.]+ us, p99 [\d.]+ us, max ([\d.]+) us",
                         r.stdout).group(1))
    assert mx < 1.0, r.stdout
    # what lcm-logger recorded: strictly increasing trigger seqs, LOCKED ones on the 10 Hz grid shifted by
    # exposure / 2 (1 ms: mid-exposure on the grid)
    trig = [rigsync.trigger_t.decode(e.data) for e in lcm.EventLog(str(out / "rig.lcm"), "r") if e.channel == "TRIGGER"]
    assert len(trig) == reports
    assert all(b.trigger_seq == a.trigger_seq + 1 for a, b in zip(trig, trig[1:]))
    assert all((t.header.t_ns + 1_000_000) % 100_000_000 == 0 for t in trig if t.header.sync == 1)


def test_rig_sim_triggered_frames_take_their_triggers_time_and_a_missed_trigger_is_flagged(tmp_path):
    # the fake camera exposes on the board's triggers (1 Hz, 2 ms, mid-exposure on the grid) and misses one
    from rigsync import netns
    why = netns.available()
    if why:
        pytest.skip(f"the camera needs a private network namespace: {why}")
    out = tmp_path / "rig"
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "sim", "--duration", "30", "--out", str(out),
                        "--sensors", "pps,trigger,camera", "--lcm", "udpm://239.255.76.67:7744?ttl=0"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    m = re.search(r"CAMERA x TRIGGER: (\d+) frames, (\d+) timed by the sync board, (\d+) with t_ns = trigger t_ns "
                  r"\+ exposure / 2 exactly; camera flags: (\d+) frames without trigger, (\d+) triggers without frame",
                  r.stdout)
    assert m, r.stdout
    frames, timed, exact, no_trigger, no_frame = map(int, m.groups())
    # the first frames come before the board's seconds are GPS seconds and before the match has two frames
    assert timed >= frames // 2 and exact == timed, r.stdout
    # the trigger the camera missed: its frame free-ran, flagged as a frame without trigger
    assert no_trigger >= 1, r.stdout
    mid = re.search(r"mid-exposure t_ns - true GPS time: median [\d.]+ us, p99 ([\d.]+) us, max ([\d.]+) us", r.stdout)
    assert mid and float(mid.group(1)) <= 1.0, r.stdout

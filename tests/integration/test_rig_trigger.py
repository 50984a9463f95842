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


def test_rig_sim_triggered_frames_take_their_triggers_time_and_faults_are_flagged(tmp_path):
    # the fake camera's Line0 is on the board (1 Hz, 2 ms, mid-exposure on the grid): one exposure per trigger; it
    # misses trigger 20, a glitch on the line exposes a frame 300 ms after trigger 25, frame 30 is lost in transport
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
    assert exact == timed, r.stdout
    # every frame against the fake's truth: each one exposed on a board trigger carries that trigger's seq and
    # time, the start-up frames included (held while the match acquires, then tied back)
    m = re.search(r"frames against the camera's exposures: (\d+) exposed on a board trigger, (\d+) of them with its "
                  r"seq and t_ns = trigger t_ns \+ exposure / 2; (\d+) wrong", r.stdout)
    assert m, r.stdout
    on_trigger, right, wrong = map(int, m.groups())
    print(f"frames matched: {right} of {on_trigger} exposed on a trigger ({frames} recorded)")
    assert right == on_trigger and wrong == 0 and on_trigger >= frames - 1 >= 30, r.stdout
    # the frames exposed on no trigger (the glitch's): none carries a trigger, each is flagged once; any flagged
    # while the match acquires or before the board's first report only among the first five
    m = re.search(r"(\d+) exposed on no trigger \(the camera's own\), (\d+) of them with a trigger .*, (\d+) after the "
                  r"first 5 frames; (\d+) lost in transport .*; (\d+) board triggers without a frame", r.stdout)
    assert m, r.stdout
    own, own_taken, own_late, lost, truth_no_frame = map(int, m.groups())
    h = {k: int(v) for k, v in re.findall(r"(\w+) (\d+)", re.search(r"camera HEALTH: (.*)", r.stdout).group(1))}
    acquiring = int(re.search(r"trigger_unmatched \d+ \(acquiring (\d+)\)", r.stdout).group(1))
    published = int(re.search(r"rigsync-camera: samples (\d+)", r.stdout).group(1))
    assert own_taken == 0 and own_late >= 1, r.stdout
    assert h["trigger_unmatched"] + h["triggered_before_reports"] == own, r.stdout
    assert acquiring + h["triggered_before_reports"] == own - own_late, r.stdout
    assert no_trigger == own_late == h["frames_without_trigger"], r.stdout
    assert h["trigger_matched"] + h["trigger_unmatched"] + h["triggered_before_reports"] == published, r.stdout
    # the missed trigger and the frame lost in transport: each trigger without a frame counted, the frame missing
    # (and any frame that arrived incomplete on a loaded machine, dropped and counted, takes its trigger's frame)
    assert truth_no_frame >= 2 and truth_no_frame <= no_frame <= truth_no_frame + h["incomplete_dropped"], r.stdout
    assert lost >= 1 and h["missing_frames"] == 1, r.stdout
    mid = re.search(r"mid-exposure t_ns - true GPS time: median [\d.]+ us, p99 ([\d.]+) us, max ([\d.]+) us", r.stdout)
    assert mid, r.stdout
    print(f"camera mid-exposure t_ns - true GPS time: p99 {mid.group(1)} us, max {mid.group(2)} us")
    assert float(mid.group(1)) <= 1.0, r.stdout

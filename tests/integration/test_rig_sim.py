"""`rigsync sim`, the main job behind `make demo`: the whole rig through the real services, end to end."""
import re
import subprocess
import sys

import lcm
import pytest

from rigsync import netns

# t_ns p99 against the truth: a correctness bound a loaded 2-core machine meets (tens of us quiet: `make bench`);
# the arrival stamp (ms), a miscounted sample (5 ms) or the wire time left in (1.5 ms) still fail it
T_NS_P99_BOUND_US = 1000.0

def run_sim(tmp_path, sensors, duration, port):
    out = tmp_path / "rig"
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "sim", "--duration", str(duration), "--out", str(out),
                        "--sensors", sensors, "--lcm", f"udpm://239.255.76.67:{port}?ttl=0"],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r.stdout, out


def channel_counts(stdout):
    counts = {}
    for line in stdout.splitlines():
        m = re.match(r"^([A-Z_]+)\s+(\d+)\s+([\d.]+)\s+(\d+)\s", line)
        if m:
            counts[m.group(1)] = (int(m.group(2)), int(m.group(4)))
    return counts


def test_rig_sim_dmu11_alone_records_and_reports_the_timestamp_error(tmp_path):
    stdout, out = run_sim(tmp_path, "dmu11", 6, 7702)
    counts = channel_counts(stdout)
    assert counts["IMU"][0] >= 1150 and counts["IMU"][1] == 0, stdout
    assert "naive (arrival time)" in stdout and "rigsync t_ns, FREE" in stdout
    p99 = float(re.search(r"rigsync t_ns, FREE\s+median\s+[\d.]+ us\s+p99\s+([\d.]+) us", stdout).group(1))
    assert p99 < T_NS_P99_BOUND_US, stdout
    # the log is lcm-logger's, readable by the LCM library
    n = sum(1 for e in lcm.EventLog(str(out / "rig.lcm"), "r") if e.channel == "IMU")
    assert n == counts["IMU"][0]


def test_rig_sim_whole_rig_locks_to_gps_and_fuses_camera_fixes(tmp_path):
    why = netns.available()
    if why:
        pytest.skip(f"the camera part needs a private network namespace: {why}")
    stdout, out = run_sim(tmp_path, "pps,dmu11,rovins,camera", 8, 7703)
    counts = channel_counts(stdout)
    for ch in ("PPS", "IMU", "INS", "CAMERA", "TAGS", "FIX", "POSE", "HEALTH"):
        assert ch in counts and counts[ch][0] > 0, f"no {ch} in the log:\n{stdout}"
        assert counts[ch][1] == 0, f"sequence gaps on {ch}:\n{stdout}"
    # every sensor reached GPS time, and its error against the truth is printed
    p99 = float(re.search(r"rigsync t_ns, LOCKED\s+median\s+[\d.]+ us\s+p99\s+([\d.]+) us", stdout).group(1))
    assert p99 < T_NS_P99_BOUND_US, stdout
    assert "INS (after its first 2 s)" in stdout and "CAMERA mid-exposure" in stdout
    # the estimator and the detector have no time base of their own: their health tells their inputs' state (GPS
    # time; their final HEALTH at shutdown may carry HOLDOVER when the PPS simulator stopped before the last frame)
    for svc in ("rigsync-estimator", "rigsync-tags"):
        assert re.search(svc + r": samples .*, sync (LOCKED|HOLDOVER),", stdout), stdout
    fix_cm = float(re.search(r"FIX: \d+ camera fixes .*position error median ([\d.]+) cm", stdout).group(1))
    assert fix_cm < 5.0, stdout
    pose_cm = float(re.search(r"POSE: \d+ fused poses; last ([\d.]+) cm", stdout).group(1))
    assert pose_cm < 10.0, stdout
    # the analysis teams get this log: every format exports it, nested tag detections included
    exp = tmp_path / "export"
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "export", str(out / "rig.lcm"), "-o", str(exp),
                        "-f", "parquet,csv,tum,mcap,rosbag2"], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    import pyarrow.parquet as pq
    tags = pq.read_table(exp / "parquet" / "TAGS.parquet").column("detections").to_pylist()
    assert any(len({d["id"] for d in row}) >= 4 for row in tags)      # a whole board of four tags in one frame
    assert "detections" in open(exp / "csv" / "TAGS.csv").readline()


def test_rig_sim_sensors_come_from_the_one_registry():
    from rigsync.sim import sensors
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "sim", "--help"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    help_text = " ".join(r.stdout.split())
    for s in sensors.SENSORS:
        assert f"{s.name}:" in help_text, (s.name, r.stdout)
    assert "default: " + ",".join(sensors.defaults()) in help_text
    assert sensors.parse("camera, dmu11,pps") == ("pps", "dmu11", "camera")      # start order: the time base first
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "sim", "--sensors", "dmu11,lidar"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode != 0 and "unknown sensor(s) lidar" in r.stderr and "rovins" in r.stderr, r.stderr

"""Bench: the timing figures the integration tests measure but assert only loosely (correctness bounds a loaded
machine meets), each against its quiet-machine target and with the load average: DMU-11 t_ns after a device reset
and a counter wrap, Rovins stamps through a pty with reader stalls and INS time against a PPS base, camera t_ns,
resend recovery and re-learning after a reconnect. It runs the tests' own scenarios (their helpers), so the figures
are those of the tests."""
import argparse
import os
import pathlib
import statistics
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
TESTS = os.path.dirname(HERE)
sys.path[:0] = [os.path.join(os.path.dirname(TESTS), "tools"), TESTS, os.path.join(TESTS, "integration")]

from rigtest import quantiles  # noqa: E402


def load():
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def verdict(value, target, unit="us"):
    return f"target < {target:g} {unit}: {'met' if value < target else 'NOT met'}"


def tmpdir(name):
    return pathlib.Path(tempfile.mkdtemp(prefix=f"rigsync-bench-timing-{name}-"))


def dmu11_reset():
    import test_dmu11_service as t
    imu, _, truth, _ = t.run_rig(tmpdir("dmu11"), 7.0, ("--start-counter", "65000", "--reset-at", "3.5"))
    errs = [abs(m.header.t_ns - int(r["t_sample_ns"])) / 1e3 for m, r in zip(imu, truth) if int(r["k"]) >= 1100]
    med, p99, mx = quantiles(errs)
    print(f"== DMU-11 t_ns 2 s after a device reset and a counter wrap ({len(errs)} samples), {load()}")
    print(f"  median {med:.1f} us  p99 {p99:.1f} us  max {mx:.1f} us   p99 {verdict(p99, 200)} "
          f"(the test's correctness bound: {t.T_NS_P99_BOUND_US:g} us)")


def rovins_stalls():
    import test_rovins_service as t
    stalls = (1.2, 2.0, 2.9, 3.6)
    ins, _, truth, _ = t.run(tmpdir("rovins"), ["--protocol", "stdbin", "--version", "3", "--rate", "10"],
                             ["--protocol", "stdbin", "--origin", t.ORIGIN], duration=5.0, serial=True,
                             meanwhile=lambda svc: t.stall(svc, stalls, 0.25))
    by_k = {int(r["k"]): r for r in truth}
    errs = [(m.header.t_ns - int(by_k[m.counter]["t_sample_ns"])) / 1e3 for m in ins if m.counter >= 10]
    wrong = sum(m.header.t_dev != int(by_k[m.counter]["validity_100us"]) for m in ins)
    med, p99, mx = quantiles([abs(e) for e in errs])
    print(f"== Rovins Std Bin over a pty, reader stopped 250 ms four times ({len(errs)} telegrams), {load()}")
    print(f"  |t_ns error| median {med:.0f} us  p99 {p99:.0f} us  max {mx:.0f} us   median {verdict(med, 200)}; "
          f"t_dev mis-unwrapped: {wrong}")


def rovins_pps_base():
    import test_rovins_service as t
    ins, _ = t.ins_minus_pps_base(tmpdir("rovins-pps"))
    offs = [abs(m.t_ins_minus_pps_ns) / 1e3 for m in ins[10:]]
    print(f"== Rovins INS time minus the PPS-base stamp over UDP ({len(offs)} telegrams after the first 10), {load()}")
    if offs:
        med, p90, mx = quantiles(offs, (0.5, 0.9, 1.0))
        print(f"  |offset| median {med:.0f} us  p90 {p90:.0f} us  max {mx:.0f} us   median {verdict(med, 2000)}")


def camera():
    import test_camera_service as t
    if not (t._built() and t._netns_works()):
        print("== camera: skipped (rigsync-camera not built or no private network namespace)")
        return
    s = t.run(tmpdir("camera"), "--fake", "ours", "--fps", 5, "--duration", 5)
    truth = {r["counter"]: r for r in s["truth"][0]}
    errs = [(f["t_ns"] - (truth[f["counter"]]["t_start_ns"] + truth[f["counter"]]["exposure_us"] * 500)) / 1e3
            for f in s["frames"]][5:]
    print(f"== camera t_ns against the true middle of exposure, after 1 s ({len(errs)} frames), {load()}")
    if errs:
        mx = max(abs(e) for e in errs)
        print(f"  median {statistics.median(errs):.0f} us  max {mx:.0f} us   max {verdict(mx, 1500)}")
    s = t.run(tmpdir("camera-resend"), "--fake", "ours", "--fps", 5, "--duration", 4, "--loss", 5)
    sent, published = t.resend_recovery(s)
    h = t.last_health(s)
    print(f"== camera resend at 0.5 % packet loss, {load()}")
    print(f"  {published} of {sent} frames recovered ({h['extra']['resent_packets']} packets resent, "
          f"{h['extra']['incomplete_dropped']} frames counted incomplete)   target: every frame: "
          f"{'met' if sent and published == sent else 'NOT met'}")
    s = t.run(tmpdir("camera-reconnect"), "--fake", "ours", "--fps", 5, "--duration", 11, "--kill-at", 2,
              "--down-s", 3, "--sensor", "640x480")
    truth = {r["counter"]: r for r in s["truth"][1]} if len(s["truth"]) > 1 else {}
    after = [f for f in s["frames"] if f["run"] == 1][2:]
    errs = [abs(f["t_ns"] - (truth[f["counter"]]["t_start_ns"] + truth[f["counter"]]["exposure_us"] * 500)) / 1e3
            for f in after if f["counter"] in truth]
    print(f"== camera t_ns after a reconnect ({len(errs)} frames after the first two), {load()}")
    if errs:
        print(f"  max {max(errs):.0f} us   {verdict(max(errs), 2000)}")


def rig_trigger():
    """The whole simulated rig with the sync board (tests/integration/test_rig_trigger.py's run): frames that took
    their trigger's time, and the camera's mid-exposure error on GPS time against the simulator's truth."""
    import re
    import subprocess
    out = tmpdir("rig-trigger")
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "sim", "--duration", "30", "--out", str(out / "rig"),
                        "--sensors", "pps,trigger,camera", "--lcm", "udpm://239.255.76.67:7744?ttl=0"],
                       capture_output=True, text=True, timeout=300, check=False)
    print(f"== whole rig with the sync board (30 s, camera 1 Hz on the board's triggers), {load()}")
    m = re.search(r"frames against the camera's exposures: (\d+) exposed on a board trigger, (\d+) of them", r.stdout)
    mid = re.search(r"mid-exposure t_ns - true GPS time: median ([\d.]+) us, p99 ([\d.]+) us, max ([\d.]+) us "
                    r"\((\d+) LOCKED", r.stdout)
    if r.returncode != 0 or not m or not mid:
        print(f"  the rig did not run (exit {r.returncode}): {(r.stdout + r.stderr)[-800:]}")
        return
    print(f"  frames with their own trigger's time: {m.group(2)} of {m.group(1)} exposed on a trigger   target: "
          f"every one: {'met' if m.group(1) == m.group(2) else 'NOT met'}")
    p99 = float(mid.group(2))
    print(f"  mid-exposure t_ns - true GPS time ({mid.group(4)} LOCKED frames): median {mid.group(1)} us  p99 "
          f"{p99:.3f} us  max {mid.group(3)} us   p99 {verdict(p99, 1.0)}")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--only", default="dmu11,rovins,rovins-pps,camera,rig-trigger",
                    help="which parts (default dmu11,rovins,rovins-pps,camera,rig-trigger)")
    a = ap.parse_args()
    parts = {"dmu11": dmu11_reset, "rovins": rovins_stalls, "rovins-pps": rovins_pps_base, "camera": camera,
             "rig-trigger": rig_trigger}
    for name in a.only.split(","):
        parts[name]()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Issue 14, bad input to the tools and the estimator: every case is a clear error naming the file and the problem,
a non-zero exit, no traceback and nothing half-written; a corrupt length field is skipped, not the end of the log."""
import os
import shutil
import struct
import subprocess
import sys
import tempfile

import numpy as np
import pytest

import rigsync
from rigsync.logwrite import write_events

import conftest_tools as ct

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.join(os.environ.get("RIGSYNC_BUILD", os.path.join(REPO, "build")), "bin")
ESTIMATOR = os.path.join(BIN, "rigsync-estimator")
CLI = [sys.executable, "-m", "rigsync.cli"]
ENV = dict(os.environ, PYTHONPATH=os.path.join(REPO, "tools"))


def run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=ENV, **kw)


def assert_clean_error(r, *parts):
    """Non-zero exit, one error line naming every part, no Python traceback."""
    assert r.returncode != 0, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    for p in parts:
        assert p in r.stderr, (p, r.stderr)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    from rigsync.sim import logsim
    d = tmp_path_factory.mktemp("badinput")
    rig, log = str(d / "rig.yaml"), str(d / "walk.lcm")
    logsim.write_rig(rig)
    logsim.simulate(log, scenario="walk", duration_s=3.0, seed=3, truth=False)
    return rig, log


def test_replay_of_a_directory_an_empty_or_a_non_lcm_file_is_an_error(rig, tmp_path):
    rig_yaml, _ = rig
    empty = tmp_path / "empty.lcm"
    empty.write_bytes(b"")
    junk = tmp_path / "junk.lcm"
    junk.write_bytes(np.random.default_rng(1).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    out = tmp_path / "out.lcm"
    for path, what in ((tmp_path, "is a directory"), (empty, "is empty"), (junk, "not an LCM log")):
        r = run([ESTIMATOR, "--rig", rig_yaml, "--replay", str(path), "--out", str(out)])
        assert_clean_error(r, str(path), what)
        assert "0 events" not in r.stderr
        assert not os.path.exists(out) and not [f for f in os.listdir(tmp_path) if ".tmp" in f]


def test_replay_skips_an_event_whose_length_field_has_a_flipped_bit(rig, tmp_path):
    """One bit flipped in one data length field: the reader resyncs on the next sync word, counts the skipped
    bytes and replays every other event (it used to stop there with rc 0 and 'skipped bytes 0')."""
    rig_yaml, log = rig
    offs = ct.event_offsets(log)
    raw = bytearray(open(log, "rb").read())
    k = len(offs) // 2
    while offs[k][2] != "IMU":
        k += 1
    off, size, _ = offs[k]
    raw[off + 24] ^= 0x04                        # bit 26 of the data length: 64 MB more than the file holds
    bad = tmp_path / "bad.lcm"
    bad.write_bytes(bytes(raw))
    good = run([ESTIMATOR, "--rig", rig_yaml, "--replay", log])
    r = run([ESTIMATOR, "--rig", rig_yaml, "--replay", str(bad)])
    assert good.returncode == 0 and r.returncode == 0, r.stderr
    assert f"{len(offs)} events" in good.stderr and "skipped bytes 0;" in good.stderr
    assert f"{len(offs) - 1} events" in r.stderr, r.stderr
    assert f"skipped bytes {size};" in r.stderr, r.stderr
    # a smaller length (the event's end inside its own payload): that event is lost, no other
    raw = bytearray(open(log, "rb").read())
    dl = struct.unpack(">I", raw[off + 24:off + 28])[0]
    raw[off + 24:off + 28] = struct.pack(">I", dl ^ 0x10)
    bad.write_bytes(bytes(raw))
    r = run([ESTIMATOR, "--rig", rig_yaml, "--replay", str(bad)])
    assert r.returncode == 0 and "skipped bytes 0;" not in r.stderr, r.stderr
    assert f"{len(offs) - 1} events" in r.stderr or f"{len(offs)} events" in r.stderr, r.stderr


def test_rig_file_with_a_misspelled_section_or_a_directory_is_an_error(rig, tmp_path):
    _, log = rig
    typo = tmp_path / "typo.yaml"
    typo.write_text("site: {origin: {lat_deg: 45.0, lon_deg: 5.0, alt_m: 200.0}}\ncamra:\n  fx: 1000.0\n")
    r = run([ESTIMATOR, "--rig", str(typo), "--replay", log])
    assert_clean_error(r, str(typo), "camra", "line 2", "unknown key")
    r = run([ESTIMATOR, "--rig", str(tmp_path), "--replay", log])
    assert_clean_error(r, str(tmp_path), "is a directory")
    assert "empty" not in r.stderr


def test_serial_port_that_is_not_one_says_so(tmp_path):
    """--port /dev/null used to say 'No such file or directory', and then retried for ever with exit 0 at the end:
    a path that exists and is no serial port is a configuration error, at once, exit 1 (a missing one may yet be
    plugged in: that one is retried)."""
    for port in ("/dev/null", str(tmp_path)):
        for svc in ("rigsync-dmu11", "rigsync-trigger"):
            r = subprocess.run([os.path.join(BIN, svc), "--port", port, "--lcm", "udpm://239.255.76.67:7807?ttl=0"],
                               capture_output=True, text=True, timeout=30)
            assert r.returncode == 1, (svc, port, r.returncode, r.stderr)
            assert port in r.stderr and "not a serial port" in r.stderr, (svc, r.stderr)
            assert "No such file" not in r.stderr


def test_inspect_and_export_of_a_directory_empty_or_non_lcm_file_are_errors(tmp_path):
    empty = tmp_path / "empty.lcm"
    empty.write_bytes(b"")
    junk = tmp_path / "junk.lcm"
    junk.write_bytes(b"not a log\n" * 300)
    for path, what in ((tmp_path, "is a directory"), (empty, "is empty"), (junk, "not an LCM log"),
                       (tmp_path / "missing.lcm", "No such file")):
        r = run(CLI + ["inspect", str(path), "--quiet", "-o", str(tmp_path / "rep")])
        assert_clean_error(r, str(path), what)
        r = run(CLI + ["export", str(path), "-o", str(tmp_path / "exp"), "--quiet"])
        assert_clean_error(r, str(path), what)
    assert not [f for f in os.listdir(tmp_path) if f.startswith("rep")]
    assert not os.path.exists(tmp_path / "exp") or not os.listdir(tmp_path / "exp")


def _unprivileged(cmd):
    """cmd as a user without root's right to read and write anything (tests run as root on the appliance)."""
    if os.geteuid() != 0:
        return cmd
    if not shutil.which("setpriv"):
        pytest.skip("running as root without setpriv: cannot drop the right to ignore file permissions")
    return ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", *cmd]


def test_unreadable_log_and_read_only_output_folder_are_errors(tmp_path):
    d = tempfile.mkdtemp(prefix="rigsync-perm-")          # a folder an unprivileged user can reach
    try:
        os.chmod(d, 0o755)
        log = os.path.join(d, "r.lcm")
        ct.make_rig_log(log, duration_s=4.0, image_hz=0.0)
        shutil.copy(log, os.path.join(d, "unreadable.lcm"))
        os.chmod(os.path.join(d, "unreadable.lcm"), 0)
        os.chmod(log, 0o644)
        ro = os.path.join(d, "ro")
        os.mkdir(ro, 0o555)
        os.chmod(ro, 0o555)
        w = os.path.join(d, "w")
        os.mkdir(w)
        os.chmod(w, 0o777)
        r = run(_unprivileged(CLI + ["inspect", os.path.join(d, "unreadable.lcm"), "--quiet", "-o",
                                     os.path.join(w, "x")]))
        assert_clean_error(r, "unreadable.lcm", "Permission denied")
        r = run(_unprivileged(CLI + ["export", os.path.join(d, "unreadable.lcm"), "--quiet", "-o", w]))
        assert_clean_error(r, "unreadable.lcm", "Permission denied")
        assert os.listdir(w) == []
        r = run(_unprivileged(CLI + ["inspect", log, "--quiet", "--no-plot", "-o", os.path.join(ro, "rep")]))
        assert_clean_error(r, ro, "Permission denied")
        r = run(_unprivileged(CLI + ["export", log, "--quiet", "-f", "csv", "-o", os.path.join(ro, "exp")]))
        assert_clean_error(r, "Permission denied")
        r = run(_unprivileged(CLI + ["export", log, "--quiet", "-f", "csv", "-o", ro]))
        assert_clean_error(r, ro, "Permission denied")
        assert os.listdir(ro) == []
    finally:
        shutil.rmtree(d, ignore_errors=True)


def test_export_into_a_full_disk_leaves_nothing_half_written(tmp_path):
    """A 192 kB tmpfs (in a private mount namespace) as the output folder; an earlier export already there must
    survive, and neither partial files, .tmp files nor a manifest may be left."""
    log = str(tmp_path / "r.lcm")
    ct.make_rig_log(log, duration_s=10.0, image_hz=2.0)
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    script = (f"mount -t tmpfs -o size=192k rigsync-full {mnt} || exit 77\n"
              f"mkdir -p {mnt}/exp/csv && echo earlier > {mnt}/exp/csv/IMU.csv\n"
              f"{' '.join(CLI)} export {log} --quiet -f csv,tum -o {mnt}/exp; rc=$?\n"
              f"echo LISTING; (cd {mnt}/exp && find . | sort); cat {mnt}/exp/csv/IMU.csv; exit $rc\n")
    ns = ["unshare", "-m"] if os.geteuid() == 0 else ["unshare", "-rm"]
    r = run(ns + ["sh", "-c", script])
    if r.returncode == 77 or "unshare" in r.stderr and "Operation not permitted" in r.stderr:
        pytest.skip(f"cannot mount a small tmpfs here: {r.stderr.strip()}")
    assert_clean_error(r, "No space left on device", "disk is full")
    listing = r.stdout.split("LISTING", 1)[1].split()
    assert listing == [".", "./csv", "./csv/IMU.csv", "earlier"], r.stdout


def _camera_log(path, n, sync):
    ev = []
    for j in range(n):
        im = rigsync.image_t()
        h = 5_000_000_000 + j * 100_000_000
        im.header = ct._header(h, h + 1000, 777 * j, j, sync)
        im.width, im.height, im.stride, im.pixel_format, im.encoding = 8, 4, 8, "Mono8", 0
        im.data = bytes(32)
        im.size, im.trigger_seq = 32, -1              # free-running: passive sync, no trigger report
        ev.append((h, "CAMERA", im.encode()))
    write_events(path, ev)


@pytest.mark.parametrize("n", [1, 3])
def test_inspect_and_export_a_log_of_one_camera_frame(tmp_path, n):
    """They failed with 'cannot convert float NaN to integer': too few FREE frames and no PPS to re-fit."""
    log = str(tmp_path / "cam.lcm")
    _camera_log(log, n, 0)
    r = run(CLI + ["inspect", log, "--quiet", "--no-plot"])
    assert r.returncode == 0, r.stderr
    assert "CAMERA" in r.stdout
    r = run(CLI + ["export", log, "--quiet", "-f", "csv", "-o", str(tmp_path / "e")])
    assert r.returncode == 0, r.stderr
    import json
    man = json.load(open(tmp_path / "e" / "rigsync_export.json"))
    st = man["channels"]["CAMERA"]
    assert st["messages"] == n and st["t_ns_refitted"] == 0
    assert "too few" in st["clock_refit"]["reason"]
    assert sorted(os.listdir(tmp_path / "e")) == ["csv", "rigsync_export.json"]

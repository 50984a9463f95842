"""Golden tests of the Rovins parsers: the real iXblue captures in tests/data decoded by build/tests/rovins_dump
and diffed against the checked text in tests/golden/rovins/. RIGSYNC_GOLDEN_REBUILD=1 rewrites the expectations
(commit a changed one with the reason)."""
import math
import os
import subprocess

import pytest
from rigtest import data_file

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
GOLDEN = os.path.join(REPO, "tests", "golden", "rovins")
BUILD = os.environ.get("RIGSYNC_BUILD", os.path.join(REPO, "build"))
DUMP = os.path.join(BUILD, "tests", "rovins_dump")
REBUILD = os.environ.get("RIGSYNC_GOLDEN_REBUILD") == "1"

CASES = [
    ("ixblue-stdbin/log_STDBIN_V2.log", "stdbin"),
    ("ixblue-stdbin/log_STDBIN_V3.log", "stdbin"),
    ("ixblue-stdbin/log_STDBIN_V3_old.log", "stdbin"),
    ("ixblue-stdbin/log_STDBIN_V4.log", "stdbin"),
    ("ixblue-stdbin/log_STDBIN_V5.log", "stdbin"),
    ("phins-ascii/captures.nmea", "ascii"),
]


def dump(path, protocol, chunk=None):
    if not os.path.exists(DUMP):
        pytest.fail(f"{DUMP} not built: run `make build`")
    cmd = [DUMP, "--protocol", protocol, path]
    if chunk:
        cmd += ["--chunk", str(chunk)]
    return subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=30).stdout


def golden_path(rel):
    return os.path.join(GOLDEN, os.path.basename(rel) + ".txt")


@pytest.mark.parametrize("rel,protocol", CASES, ids=[os.path.basename(c[0]) for c in CASES])
def test_rovins_capture_decodes_as_checked_in(rel, protocol):
    out = dump(data_file(rel), protocol)
    gp = golden_path(rel)
    if REBUILD:
        with open(gp, "w") as f:
            f.write(out)
    with open(gp) as f:
        expected = f.read()
    assert out == expected, f"{rel}: decode differs from {gp} (RIGSYNC_GOLDEN_REBUILD=1 to accept)"


@pytest.mark.parametrize("rel,protocol", CASES, ids=[os.path.basename(c[0]) for c in CASES])
def test_rovins_decode_does_not_depend_on_read_sizes(rel, protocol):
    path = data_file(rel)
    whole = dump(path, protocol)
    for chunk in (1, 13):
        assert dump(path, protocol, chunk) == whole, f"{rel}: fed {chunk} B at a time, it decodes differently"


def facts(text, first_word):
    return [ln.strip() for ln in text.splitlines() if ln.strip().startswith(first_word)]


def test_rovins_readme_facts_v2_v3():
    v2 = dump(data_file("ixblue-stdbin/log_STDBIN_V2.log"), "stdbin")
    assert "nav 03e3ffff ext_nav 00000000 ext_sensor 00000000 nav_data 0 validity 9215311 counter 2" in v2
    assert "heading_deg 209.981995" in v2 and "roll_deg 0.0160000008 pitch_deg 0.206" in v2
    assert "lat_deg 2.1332412116407853 lon_deg 48.000037178805215" in v2 and "alt_m 1.05470824" in v2
    assert "date 1/1/2006" in v2 and "cog_deg 266.968475 sog_m_s 0.0277781226" in v2
    v3 = dump(data_file("ixblue-stdbin/log_STDBIN_V3.log"), "stdbin")
    frames = facts(v3, "frame ")
    assert len(frames) == 17
    counters = [int(f.split()[-1]) for f in frames]
    assert counters == list(range(8, 25))
    validity = [int(f.split()[-3]) for f in frames]
    assert validity[0] == 566983535
    # +10000 ticks (1 s) a frame; the INS stamped two of them one 100 us tick early
    assert all(566983535 + 10000 * i - v in (0, 1) for i, v in enumerate(validity))
    assert all("nav 7fe3ffff ext_nav 00000007 ext_sensor " in f for f in frames)
    # frame 12 came without the two GNSS blocks (92 B shorter); its sizes still add up
    masks = [f.split()[13] for f in frames]
    assert masks == ["00005ed7"] * 11 + ["00005ed1"] + ["00005ed7"] * 5
    assert [f.split()[7] for f in frames] == ["729"] * 11 + ["637"] + ["729"] * 5
    assert facts(v3, "utc validity")[0] == "utc validity 566980000 source 0"
    assert facts(v3, "gnss1")[0].startswith("gnss1 validity 566981130 id 0 quality 4 lat 48.899099985758461")
    assert facts(v3, "quat ")[0] == "quat 0.999964654 -0.00706720445 0.00454969797 -3.1853564e-05"
    assert facts(v3, "date")[0] == "date 14/3/2019"
    assert "end frames 17 partial 0 answers 0 checksum_errors 0 size_errors 0 resyncs 0" in v3


def test_rovins_two_frames_behind_garbage(tmp_path):
    blob = bytes([0, 0x49, 0x58, 9, 0xFF, 0x41, 0x4E, 1, 0x49, 0x58, 4, 0, 0x13, 0x24, 0x49])
    with open(data_file("ixblue-stdbin/log_STDBIN_V4.log"), "rb") as f:
        v4 = f.read()
    with open(data_file("ixblue-stdbin/log_STDBIN_V5.log"), "rb") as f:
        v5 = f.read()
    p = tmp_path / "garbage_then_two.bin"
    p.write_bytes(blob + v4 + v5)
    out = dump(str(p), "stdbin")
    frames = facts(out, "frame ")
    assert len(frames) == 2
    assert frames[0].endswith("validity 8715306 counter 23") and frames[1].endswith("validity 8715456 counter 22")
    assert f"end {len(blob) + len(v4)} " in frames[0]
    assert "checksum_errors 0" in out and f"discarded {len(blob)}" in out


def test_rovins_bad_checksum_rejected_counted_next_kept(tmp_path):
    with open(data_file("ixblue-stdbin/log_STDBIN_V3.log"), "rb") as f:
        data = bytearray(f.read())
    data[729 + 300] ^= 0x10          # a payload byte of frame 2
    p = tmp_path / "bad_checksum.bin"
    p.write_bytes(bytes(data))
    out = dump(str(p), "stdbin")
    frames = facts(out, "frame ")
    assert len(frames) == 16
    assert [int(f.split()[-1]) for f in frames][:3] == [8, 10, 11]
    assert facts(out, "reject")[0].startswith("reject -4: checksum: computed")
    assert "checksum_errors 1 " in out


def test_rovins_ascii_bad_checksum_line_rejected():
    out = dump(data_file("phins-ascii/captures.nmea"), "ascii")
    assert facts(out, "reject") == ["reject -1: checksum: computed 0x70, sentence says 0x78"]
    assert "end bursts 3 sentences 33 unknown 0 checksum_errors 1 format_errors 0" in out
    assert "heading_deg 116.581001" in out and "utm U 32 east 489284.01899999997" in out


# ---- the same captures replayed through the real service (gpsd style): its ins_t messages as text ----

LCM_URL = "udpm://239.255.76.67:7710?ttl=0"


def ins_text(m):
    """Every ins_t field that does not depend on when the test ran (host-based times are left out)."""
    h = m.header
    t = f"t_ns {h.t_ns}" if m.ins_time else "t_ns host-based"
    # a host-based time's sigma depends on the run too (the envelope's scatter of the arrival delays): only that it
    # is stated, positive and at least the uncalibrated delivery floor's 150 us
    if m.ins_time:
        sigma = f"sigma_ns {h.t_sigma_ns:.0f}"
    else:
        sigma = "sigma_ns host-based" if math.isfinite(h.t_sigma_ns) and h.t_sigma_ns >= 150e3 else \
            f"sigma_ns {h.t_sigma_ns} (not a stated host-based sigma)"
    # header.t_dev is left out too: replayed faster than real time, the core re-bases it on host time
    out = [f"ins seq {h.seq} sync {h.sync} {t} {sigma}"]
    for name in m.__slots__:
        if name == "header":
            continue
        v = getattr(m, name)
        if isinstance(v, float):
            v = f"{v:.9g}"
        elif isinstance(v, (list, tuple)):
            v = " ".join(f"{x:.9g}" if isinstance(x, float) else str(x) for x in v)
        out.append(f"  {name} {v}")
    return "\n".join(out)


def frames_of(data):
    out, i = [], 0
    while i + 17 <= len(data):
        v = data[i + 2]
        off = {2: 11, 3: 15, 4: 17, 5: 17}[v]
        size = int.from_bytes(data[i + off:i + off + 2], "big")
        out.append(data[i:i + size])
        i += size
    return out


def replay(tmp_path, datagrams, args, expect):
    import socket
    import sys
    import time

    sys.path.insert(0, os.path.join(REPO, "tests"))
    import rigsync
    from rigtest import Collector, start, stop
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    col = Collector(LCM_URL, {"INS": rigsync.ins_t})
    svc = start([os.path.join(BUILD, "bin", "rigsync-rovins"), "--udp", f"127.0.0.1:{port}", "--lcm", LCM_URL,
                 *args], log=str(tmp_path / "svc.log"))
    try:
        time.sleep(0.4)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for d in datagrams:
            s.sendto(d, ("127.0.0.1", port))
            time.sleep(0.02)
        s.close()
        col.wait_for("INS", lambda m: len(col.get("INS")) >= expect, 5)
        time.sleep(0.2)
    finally:
        stop(svc)
        col.close()
    return col.get("INS"), open(tmp_path / "svc.log").read()


SERVICE_CASES = {
    "service_stdbin.txt": (["log_STDBIN_V2.log", "log_STDBIN_V3.log", "log_STDBIN_V3_old.log", "log_STDBIN_V4.log",
                            "log_STDBIN_V5.log"], ["--protocol", "stdbin", "--origin", "48.8991,2.062,3000"], 21),
    "service_ascii.txt": (None, ["--protocol", "ascii", "--origin", "53.1,8.84,0"], 3),
}


@pytest.mark.parametrize("golden", sorted(SERVICE_CASES))
def test_rovins_service_output_as_checked_in(tmp_path, golden):
    files, args, expect = SERVICE_CASES[golden]
    if files:
        grams = []
        for f in files:
            with open(data_file(f"ixblue-stdbin/{f}"), "rb") as fh:
                grams += frames_of(fh.read())
    else:
        with open(data_file("phins-ascii/captures.nmea"), "rb") as fh:
            grams = [fh.read()]     # one datagram: the bursts inside it are found by the sentence rules
    ins, log = replay(tmp_path, grams, args, expect)
    assert len(ins) == expect, log
    out = "\n".join(ins_text(m) for m in ins) + "\n"
    gp = os.path.join(GOLDEN, golden)
    if REBUILD:
        with open(gp, "w") as f:
            f.write(out)
    with open(gp) as f:
        expected = f.read()
    assert out == expected, f"service output differs from {gp} (RIGSYNC_GOLDEN_REBUILD=1 to accept)"
